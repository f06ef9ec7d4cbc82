"""--config BUILD.toml: `dflog build --config` writes the very bytes the Python build with the same
keys writes; flags override the file; every key is validated by name and type."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from analysis.options import ConventionalParams
from analysis.rebuild import BuildConfig, build_maps
from analysis.rebuild.config_file import load_build_config
from dflog.app.cli import main
from dflog.app.commands import build, metrics, tune, view
from dflog.app.commands.options import build_options
from dflog.errors import ConfigError
from recorders.importers.table import import_table

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "recorders" / "importers" / "examples" / "pioneer8" / "mapping.toml"
BUILD_TOML = """\
resolution = 0.1
snapshot = "end"
extent = [-1.0, -2.0, 4.0, 2.0]
clamp = [0.02, 0.98]
sonar_tolerance = 0.15
max_occupied = 0.9
pose_topic = "/pose"
laser_deskew = false

[conventional]
t_occ = 0.7
t_free = 0.3
"""
SAME_KEYS = BuildConfig(resolution=0.1, snapshot="end", extent=(-1.0, -2.0, 4.0, 2.0),
                        clamp=(0.02, 0.98), sonar_tolerance=0.15, max_occupied=0.9,
                        pose_topic="/pose", laser_deskew=False,
                        conventional=ConventionalParams(t_occ=0.7, t_free=0.3))


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "pioneer8.mcap"
    import_table(EXAMPLE, out)
    return out


def write(folder: Path, text: str) -> Path:
    path = folder / "BUILD.toml"
    path.write_text(text)
    return path


def test_the_file_is_the_same_build_config(tmp_path: Path) -> None:
    assert load_build_config(write(tmp_path, BUILD_TOML)) == SAME_KEYS
    assert load_build_config(write(tmp_path, "")) == BuildConfig()


def test_build_with_config_is_byte_for_byte_the_python_build(recording: Path,
                                                            tmp_path: Path) -> None:
    config = write(tmp_path, BUILD_TOML)
    assert main(["build", str(recording), "--config", str(config),
                 "--out", str(tmp_path / "cli")]) == 0
    build_maps(recording, SAME_KEYS, tmp_path / "python")
    cli = sorted(p.relative_to(tmp_path / "cli") for p in (tmp_path / "cli").rglob("*"))
    python = sorted(p.relative_to(tmp_path / "python") for p in (tmp_path / "python").rglob("*"))
    assert cli == python and len(cli) > 10
    for name in cli:
        if (tmp_path / "cli" / name).is_file():
            assert (tmp_path / "cli" / name).read_bytes() == (
                tmp_path / "python" / name).read_bytes(), name


def parsed(module: object, argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    module.configure(parser)
    return parser.parse_args(argv)


def test_flags_override_the_file_on_every_command(tmp_path: Path) -> None:
    config = str(write(tmp_path, BUILD_TOML))
    args = parsed(build, ["REC", "--out", "D", "--config", config, "--resolution", "0.2",
                          "--clamp", "0.1", "0.9", "--pose-topic", "/pose/truth"])
    options = build_options(args)
    assert (options["resolution"], options["clamp"], options["pose_topic"]) == (
        0.2, (0.1, 0.9), "/pose/truth")
    assert options["snapshot"] == "end" and options["max_occupied"] == 0.9  # from the file
    assert build_options(parsed(build, ["REC", "--out", "D"])) == {}  # nothing given
    for module, argv in ((view, ["REC"]), (metrics, ["REC", "--out", "m.csv"]),
                         (tune, ["REC", "--sensor", "sonar", "--out", "p.toml"])):
        options = build_options(parsed(module, [*argv, "--config", config,
                                                "--pose-topic", "/pose/truth"]))
        assert options["pose_topic"] == "/pose/truth" and options["resolution"] == 0.1, module


@pytest.mark.parametrize(("text", "message"), [
    ("resolutoin = 0.1", r"resolutoin: unknown key \(expected one of: resolution,"),
    ('"a\\nb" = 0.1', r'"a\\nb": unknown key'),  # a quoted key is named quoted, on one line
    ('resolution = "fine"', r"resolution: expected a finite number, got 'fine'"),
    ("extent = [0, 0, 1]", r"extent: expected a list of 4 numbers, got \[0, 0, 1\]"),
    ("laser_deskew = 1", r"laser_deskew: expected true or false, got 1"),
    ("laser_group = 1.5", r"laser_group: expected an integer, got 1.5"),
    ("snapshot = true", r"snapshot: expected a string or a finite number, got True"),
    ("[conventional]\nt_occ = 'high'", r"conventional\.t_occ: expected a finite number"),
    ("[conventional]\nlevel = 3", r"conventional\.level: unknown key"),
    ("[conventional]\nt_occ = 0.2\nt_free = 0.3", r"conventional: conventional approach: "
                                                  r"thresholds t_free=0.3"),
    ("clamp = [0.6, 0.9]", r"build config: clamp \(0\.6, 0\.9\), expected"),
    ("resolution = 0.1\nresolution = 0.2", r"TOML syntax error"),
])
def test_bad_keys_are_refused_by_name(tmp_path: Path, text: str, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ConfigError, match=rf"^{path}: .*{message}" if "syntax" in message
                       else rf"^{path}: {message}"):
        load_build_config(path)


def test_a_bad_file_is_one_line_on_the_command_line(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    path = write(tmp_path, "resolution = -1")
    assert main(["build", "x.mcap", "--config", str(path), "--out", str(tmp_path / "o")]) == (
        ConfigError.exit_code)
    assert capsys.readouterr().err.strip() == (
        f"dflog build: error: {path}: build config: resolution -1.0, expected a positive "
        f"cell size in metres")
