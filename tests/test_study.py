"""dflog study: the spec's checks, the paired statistics, and results equal to dflog metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from analysis.rebuild.config_file import load_build_options
from analysis.stats import bootstrap_interval, paired_difference
from analysis.study import plan_jobs
from analysis.study_spec import parse_spec
from dflog.app.cli import main
from dflog.errors import ConfigError, DflogError

REPO = Path(__file__).resolve().parents[1]
ENV1 = REPO / "recordings" / "env1" / "env1.mcap"
ENV2 = REPO / "recordings" / "env2" / "env2.mcap"


def test_bootstrap_interval_of_known_cases() -> None:
    # Every difference the same: every resample has that mean.
    assert bootstrap_interval(np.full(7, 0.25)) == (0.25, 0.25)
    # Two recordings, 0 and 1: a resample's mean is 0, 1/2 or 1 with chances 1/4, 1/2, 1/4, so
    # the 2.5th percentile is 0 and the 97.5th is 1.
    assert bootstrap_interval(np.array([0.0, 1.0])) == (0.0, 1.0)
    # One recording: no spread at all.
    assert bootstrap_interval(np.array([-3.0])) == (-3.0, -3.0)
    low, high = bootstrap_interval(np.array([]))
    assert np.isnan(low) and np.isnan(high)


def test_paired_difference_counts_wins_in_the_metrics_sense() -> None:
    a = np.array([0.1, 0.3, 0.5, np.nan, 0.2])
    b = np.array([0.2, 0.1, 0.5, 0.4, 0.1])
    higher = paired_difference(a, b, sense=1)
    assert (higher.n, higher.a_wins, higher.b_wins, higher.ties, higher.missing) == (4, 2, 1, 1, 1)
    assert higher.mean == pytest.approx((-0.1 + 0.2 + 0.0 + 0.1) / 4)
    assert higher.low <= higher.mean <= higher.high
    lower = paired_difference(a, b, sense=-1)  # e.g. Brier: smaller is better
    assert (lower.a_wins, lower.b_wins) == (1, 2)


SPEC = {
    "study": {"name": "t", "metrics": ["f1", "match_bits"]},
    "configuration": [{"name": "df", "fusion": "bayes-trust"},
                      {"name": "ct", "grid": "conventional",
                       "conventional_baseline": "common-threshold"}],
    "recordings": {"rooms": ["env1"], "seeds": [1, 2]},
    "pair": [{"a": "df", "b": "ct"}],
}


def with_change(path: tuple[object, ...], value: object) -> dict:
    """SPEC with one value replaced (a deep copy)."""
    import copy

    spec = copy.deepcopy(SPEC)
    target = spec
    for step in path[:-1]:
        target = target[step]
    target[path[-1]] = value
    return spec


@pytest.mark.parametrize(("path", "value", "message"), [
    (("colour",), "red", r"the spec: unknown key 'colour'"),
    (("configuration", 0, "fusoin"), "max",
     r"configuration 'df' fusoin: unknown key \(expected one of: name, grid, resolution,"),
    (("configuration", 0, "resolution"), "fine",
     r"configuration 'df' resolution: expected a finite number, got 'fine'"),
    (("base",), {"extent": [0, 0, 1]},
     r"\[base\] extent: expected a list of 4 numbers, got \[0, 0, 1\]"),
    (("base",), 3, r"\[base\]: expected a table, got 3"),
    (("configuration", 1), "ct", r"configuration\[1\]: expected a table"),
    (("configuration", 0, "fusion"), "mean",
     r"configuration 'df': build config: fusion 'mean', expected one of"),
    (("configuration", 1, "grid"), "stepan", r"configuration 'ct' grid: 'stepan', expected"),
    (("configuration", 1, "conventional"), {"t_occ": 0.6, "k": 3},
     r"configuration 'ct' conventional.k: unknown key \(expected one of: t_occ,"),
    (("configuration", 0, "snapshot"), "station",
     r"configuration 'df' snapshot: a study scores"),
    (("configuration", 1, "name"), "df", r"configuration 'df': named twice"),
    (("pair", 0, "b"), "laser", r"pair\[0\] b: 'laser', expected a configuration name"),
    (("study", "metrics"), ["f1", "f2"], r"\[study\] metrics: unknown metric 'f2'"),
    (("recordings", "rooms"), ["env9"], r"\[recordings\] rooms: unknown room 'env9'"),
    (("recordings", "seeds"), [1, 1], r"\[recordings\] seeds: \[1, 1\] repeats a seed"),
    (("base",), {"resolution": -1.0}, r"configuration 'df': build config: resolution -1.0"),
    (("evaluation",), {"clamp": [0.6, 0.9]},
     r"\[evaluation\] clamp: \[0.6, 0.9\], expected \[low, high\] with 0 <= low < 0.5"),
    (("evaluation",), {"walls": "centre"}, r"\[evaluation\] walls: 'centre', expected one of"),
    (("evaluation",), {"margins": {"f2": 0.1}}, r"\[evaluation\] margins: unknown key 'f2'"),
    (("evaluation",), {"margins": {"f1": -0.1}}, r"\[evaluation\] margins f1: -0.1"),
    (("evaluation",), {"sweep": {"clamp": []}}, r"\[evaluation\] sweep clamp: \[\]"),
    (("evaluation",), {"alpha": 1.5}, r"\[evaluation\] alpha: 1.5"),
    (("pair", 0, "primary"), "yes", r"pair\[0\] primary: 'yes', expected true or false"),
    (("recordings", "generated_rooms"), -2, r"\[recordings\] generated_rooms: -2"),
    (("recordings", "generated_seeds"), [], r"\[recordings\] generated_seeds: \[\]"),
    (("recordings", "seeds"), [-1], r"\[recordings\] seeds: -1, expected integers >= 0"),
])
def test_a_bad_spec_is_refused_naming_the_key(path: tuple[object, ...], value: object,
                                              message: str) -> None:
    with pytest.raises(DflogError, match=r"^spec.toml: " + message):
        parse_spec(with_change(path, value), "spec.toml")


def test_the_command_refuses_a_bad_spec_before_anything_is_built(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text('[[configuration]]\nname = "a"\nfilter_preset = "paper"\nfusoin = "max"\n'
                    '[recordings]\nrooms = ["env1"]\n')
    out = tmp_path / "out"
    assert main(["study", str(spec), "--out", str(out)]) == 2
    assert "configuration 'a' fusoin: unknown key" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(("table", "key", "value", "toml"), [
    ("[base]", "resolutoin", 0.1, "resolutoin = 0.1"),
    ("configuration 'df'", "laser_group", 1.5, "laser_group = 1.5"),
    ("configuration 'df'", "conventional", {"t_occ": "high"}, "[conventional]\nt_occ = 'high'"),
])
def test_a_bad_build_key_is_worded_alike_in_a_spec_and_a_build_toml(
        tmp_path: Path, table: str, key: str, value: object, toml: str) -> None:
    build_toml = tmp_path / "BUILD.toml"
    build_toml.write_text(toml)
    with pytest.raises(ConfigError) as from_file:
        load_build_options(build_toml)
    spec = with_change(("base",), {key: value}) if table == "[base]" \
        else with_change(("configuration", 0, key), value)
    with pytest.raises(DflogError) as from_spec:
        parse_spec(spec, "spec.toml")
    file_says = str(from_file.value).removeprefix(f"{build_toml}: ")
    assert str(from_spec.value) == f"spec.toml: {table} {file_says}"


def test_the_evaluation_and_the_generated_rooms_are_read_as_written() -> None:
    spec = parse_spec({**SPEC, "evaluation": {
        "clamp": [0.05, 0.95], "walls": "faces", "alpha": 0.01, "margins": {"f1": 0.02},
        "sweep": {"clamp": [[0.001, 0.999], [0.05, 0.95]], "walls": ["faces"]}},
        "recordings": {"rooms": ["env1"], "seeds": [1, 2], "generated_rooms": 3,
                       "generated_seeds": [4]},
        "pair": [{"a": "df", "b": "ct", "primary": True}, {"a": "ct", "b": "df"}]},
        "spec.toml")
    evaluation = spec.evaluation
    assert (evaluation.clamp, evaluation.walls, evaluation.alpha) == ((0.05, 0.95), "faces",
                                                                      0.01)
    assert (evaluation.margin("f1"), evaluation.margin("brier")) == (0.02, 0.0)
    assert evaluation.sweep_clamps == ((0.001, 0.999), (0.05, 0.95))
    assert evaluation.sweep_walls == ("faces",)
    assert spec.generated == ("random:1", "random:2", "random:3")
    assert spec.generated_seeds == (4,)
    assert spec.primary == (("df", "ct"),) and spec.pairs == (("df", "ct"), ("ct", "df"))
    jobs = plan_jobs(spec, ["a.mcap"])
    assert jobs[0].options.clamp == (0.05, 0.95) and jobs[0].evaluation == evaluation


def test_configurations_that_share_their_lgms_share_one_build() -> None:
    spec = parse_spec({**SPEC, "configuration": [
        *SPEC["configuration"], {"name": "coarse", "resolution": 0.1}]}, "spec.toml")
    jobs = plan_jobs(spec, ["a.mcap", "b.mcap"])
    assert [(job.recording, [v.name for v in job.variants]) for job in jobs] == [
        ("a.mcap", ["df", "ct"]), ("a.mcap", ["coarse"]),
        ("b.mcap", ["df", "ct"]), ("b.mcap", ["coarse"])]


def test_a_study_gives_what_dflog_metrics_gives_for_the_same_builds(tmp_path: Path) -> None:
    spec = tmp_path / "two.toml"
    spec.write_text(f"""
[study]
name = "two"
metrics = ["f1", "iou", "chamfer_m", "brier", "match_bits"]
[[configuration]]
name = "df"
fusion = "bayes-trust"
[[configuration]]
name = "ct"
grid = "conventional"
conventional_baseline = "common-threshold"
fusion = "layered"
[recordings]
files = ["{ENV1}", "{ENV2}"]
[[pair]]
a = "df"
b = "ct"
""")
    out = tmp_path / "study"
    assert main(["study", str(spec), "--out", str(out), "--workers", "1", "--no-progress",
                 "--no-figures"]) == 0
    results = pl.read_parquet(out / "results.parquet")
    assert results.height == 2 * 2 * 5
    assert results.equals(pl.read_csv(out / "results.csv", schema=results.schema))
    for name, grid, flags in (("df", "fused", ["--fusion", "bayes-trust"]),
                              ("ct", "conventional", ["--fusion", "layered",
                                                      "--conventional-baseline",
                                                      "common-threshold"])):
        metrics_out = tmp_path / f"{name}.parquet"
        assert main(["metrics", str(ENV1), str(ENV2), "--out", str(metrics_out), "--grids",
                     grid, "--workers", "1", "--no-progress", *flags]) == 0
        expected = pl.read_parquet(metrics_out).filter(
            pl.col("metric").is_in(results["metric"].unique().to_list()))
        mine = results.filter(pl.col("configuration") == name)
        key = ["recording", "metric"]
        joined = mine.join(expected, on=key, suffix="_metrics")
        assert joined.height == expected.height == 10
        assert joined["value"].to_list() == joined["value_metrics"].to_list()
        assert (joined["grid"] == grid).all()
    text = (out / "study.md").read_text()
    assert "| df | ct |" in text and "2 configurations x 2 recordings" in text


def test_a_build_config_file_is_the_base_under_the_specs_own(tmp_path: Path) -> None:
    from analysis.study_spec import load_spec

    spec = tmp_path / "s.toml"
    spec.write_text('[base]\nfusion = "max"\n[[configuration]]\nname = "a"\n'
                    '[[configuration]]\nname = "b"\nfusion = "layered"\n'
                    '[recordings]\nrooms = ["env1"]\n')
    loaded = load_spec(spec, {"resolution": 0.1, "fusion": "bayes", "snapshot": "station"})
    options = [dict(c.options) for c in loaded.configurations]
    assert [(o["resolution"], o["fusion"], o["snapshot"]) for o in options] == [
        (0.1, "max", "end"), (0.1, "layered", "end")]


def test_results_move_into_place_only_when_all_are_written(tmp_path: Path) -> None:
    from dflog.world.output_files import results_into

    out = tmp_path / "study"
    (out / "figures").mkdir(parents=True)
    (out / "study.md").write_text("earlier")
    (out / "figures" / "old.png").write_bytes(b"earlier")

    with pytest.raises(KeyboardInterrupt), results_into(out) as folder:
        (folder / "study.md").write_text("new")  # stopped after the first file
        raise KeyboardInterrupt
    assert (out / "study.md").read_text() == "earlier"
    assert sorted(p.name for p in out.rglob("*")) == ["figures", "old.png", "study.md"]

    with results_into(out) as folder:
        (folder / "study.md").write_text("new")
        (folder / "figures").mkdir()
        (folder / "figures" / "new.png").write_bytes(b"new")
    assert (out / "study.md").read_text() == "new"
    assert sorted(p.name for p in out.rglob("*")) == ["figures", "new.png", "study.md"]


def test_a_second_study_into_the_same_folder_is_refused(tmp_path: Path, capsys) -> None:
    from dflog.world.output_files import output_lock

    spec = tmp_path / "one.toml"
    spec.write_text(f"""
[study]
name = "one"
metrics = ["f1"]
[[configuration]]
name = "df"
[recordings]
files = ["{ENV1}"]
""")
    out = tmp_path / "study"
    out.mkdir()
    with output_lock(out):  # a first study is running
        assert main(["study", str(spec), "--out", str(out), "--workers", "1",
                     "--no-progress", "--no-figures"]) == 2
    assert "another dflog run" in capsys.readouterr().err
    assert list(out.iterdir()) == []


def one_file_spec(tmp_path: Path, files: list[str]) -> Path:
    spec = tmp_path / "one.toml"
    names = ", ".join(f'"{f}"' for f in files)
    spec.write_text(f'[study]\nname = "one"\nmetrics = ["f1"]\n[[configuration]]\nname = "df"\n'
                    f'[recordings]\nfiles = [{names}]\n')
    return spec


def earlier_study(tmp_path: Path) -> Path:
    out = tmp_path / "study"
    out.mkdir()
    (out / "study.md").write_text("earlier")
    (out / "results.csv").write_text("earlier")
    return out


def cut_recording(tmp_path: Path) -> Path:
    cut = tmp_path / "cut.mcap"
    data = ENV1.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    return cut


@pytest.mark.parametrize(("case", "status"), [
    ("cut", 4), ("no blueprint", 4), ("empty folder", 2), ("missing", 2), ("glob", 2)])
def test_a_study_with_a_bad_recording_is_refused_and_the_earlier_results_stay(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, status: int) -> None:
    if case == "cut":
        files, message = [str(cut_recording(tmp_path))], "cut.mcap"
    elif case == "no blueprint":  # an imported CARMEN log has no floor plan
        plain = tmp_path / "intel.mcap"
        log = REPO / "recordings" / "carmen" / "intel-corrected.log.gz"
        assert main(["import", "carmen", str(log), "--out", str(plain)]) == 0
        files, message = [str(plain)], "no blueprint attached"
    elif case == "empty folder":
        (tmp_path / "none").mkdir()
        files, message = [str(tmp_path / "none")], "holds no .mcap recording"
    elif case == "missing":
        files, message = [str(tmp_path / "gone.mcap")], "no such file or directory"
    else:
        files, message = [str(tmp_path / "*.nothing")], "no recording matches"
    capsys.readouterr()
    out = earlier_study(tmp_path)
    spec = one_file_spec(tmp_path, files)
    assert main(["study", str(spec), "--out", str(out), "--workers", "1", "--no-progress",
                 "--no-figures"]) == status
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "study.md"]
    assert (out / "study.md").read_text() == "earlier"


def test_a_refused_study_creates_no_output_folder(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    spec = one_file_spec(tmp_path, [str(tmp_path / "gone.mcap")])
    out = tmp_path / "new"
    assert main(["study", str(spec), "--out", str(out), "--no-progress"]) == 2
    assert not out.exists() and not (tmp_path / ".new.lock").exists()


def test_a_spec_that_is_a_fifo_is_refused_without_waiting(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import os

    fifo = tmp_path / "spec.toml"
    os.mkfifo(fifo)
    out = tmp_path / "out"
    assert main(["study", str(fifo), "--out", str(out)]) == 2
    assert "FIFO" in capsys.readouterr().err
    assert not out.exists()


def test_an_unreachable_scheduler_is_refused_before_the_output_folder_exists(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import socket

    with socket.socket() as probe:  # a port nobody listens on: bound, never listening
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
        spec = one_file_spec(tmp_path, [str(ENV1)])
        out = tmp_path / "out"
        assert main(["study", str(spec), "--out", str(out), "--no-progress",
                     "--cluster", f"tcp://127.0.0.1:{port}"]) == 2
    assert "cannot reach the Dask scheduler" in capsys.readouterr().err
    assert not out.exists()
