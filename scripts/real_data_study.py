"""The real-data study of docs/real-data.md: every number of its tables and its pictures.

    uv run python scripts/real_data_study.py [--out docs/real-data] [--duration 120]

1. The six shipped CARMEN logs (recordings/carmen): IoU of the laser map's occupied cells against
   OctoMap's at 0 and 1 cell (``analysis.octomap_reference``) for the default options, the
   ``paper-v1`` recipe and the variants the defaults were chosen among; a side-by-side PNG of
   dflog's default map and OctoMap's per log.
2. Simulated continuous drives of env1-env4 (seed 1): the share of the blueprint-free cells that
   the sonar LGM calls occupied within the robot's radius of the true path (the floor it swept,
   ``robot_radius`` of the recording's rig) and within 0.5 m of it (which also holds the free
   cells in front of the walls it passed), and F1 and MATCH of the sonar, laser and fused maps
   against the blueprint.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from analysis.align import blueprint_on
from analysis.metrics import occupancy_confusion, path_corridor_share
from analysis.octomap_reference import (
    occupancy_iou,
    occupied_centres,
    octomap_occupied,
    point_clouds,
    read_flaser,
)
from analysis.rebuild import BuildConfig, build_maps
from analysis.rebuild.config import RECIPES
from dflog.recording.reader import open_recording
from recorders.importers.carmen import import_carmen
from recorders.sim.session import robot_radius, simulate

CARMEN = Path("recordings/carmen")
LOGS = ("intel", "aces", "seattle", "orebro", "belgioioso", "fhw")
ROOMS = ("env1", "env2", "env3", "env4")
CORRIDOR_M = 0.5  # the wide corridor: the swept floor and the free cells in front of the walls
DEFAULT = BuildConfig(snapshot="end")
LASER_VARIANTS = {
    "default": DEFAULT,
    "paper-v1": replace(RECIPES["paper-v1"], snapshot="end"),
    "clear:5": replace(DEFAULT, laser_no_return="clear:5"),
    "clear-if-neighbours:5": replace(DEFAULT, laser_no_return="clear-if-neighbours:5"),
    "clear-if-neighbours:R": replace(DEFAULT, laser_no_return="clear-if-neighbours:R"),
    "clear:R": replace(DEFAULT, laser_no_return="clear:R"),
    "wedge": replace(DEFAULT, laser_footprint="wedge"),
    "laser_tolerance 0.05": replace(DEFAULT, laser_tolerance=0.05),
}
SONAR_VARIANTS = {
    "default (ignore, floor)": DEFAULT,
    "paper-v1": replace(RECIPES["paper-v1"], snapshot="end"),
    "ignore, murphy": replace(DEFAULT, sonar_region_two="murphy"),
    "clear:R, floor": replace(DEFAULT, sonar_no_echo="clear:R"),
    "clear:R, murphy": replace(DEFAULT, sonar_no_echo="clear:R", sonar_region_two="murphy"),
}


def _picture(path: Path, name: str, ours: np.ndarray, grid, reference: np.ndarray) -> None:
    """dflog's map as map_server reads it (occupied black, free white, unknown grey) beside
    OctoMap's occupied cells (black) rasterised on the same grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = grid.frame
    extent = (f.origin_x, f.origin_x + f.width * f.resolution, f.origin_y,
              f.origin_y + f.height * f.resolution)
    percent = grid.occupancy().astype(np.int16)
    dflog_image = np.where(percent < 0, 0.8, np.where(percent / 100 > 0.65, 0.0, 1.0))
    octomap_image = np.ones(percent.shape)
    cols = np.floor((reference[:, 0] - f.origin_x) / f.resolution).astype(int)
    rows = np.floor((reference[:, 1] - f.origin_y) / f.resolution).astype(int)
    on = (cols >= 0) & (cols < f.width) & (rows >= 0) & (rows < f.height)
    octomap_image[rows[on], cols[on]] = 0.0
    fig, axes = plt.subplots(1, 2, figsize=(16, 8.5), sharex=True, sharey=True)
    for ax, image, title in ((axes[0], dflog_image, f"dflog laser LGM, {len(ours)} occupied"),
                             (axes[1], octomap_image,
                              f"OctoMap z = 0, {len(reference)} occupied")):
        ax.imshow(image, origin="lower", extent=extent, cmap="gray", vmin=0, vmax=1,
                  interpolation="nearest")
        ax.set_title(title)
    fig.suptitle(f"{name}-corrected at 0.05 m, default options (grey: unknown to dflog)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def carmen_study(out: Path, folder: Path) -> None:
    rows = {variant: [] for variant in LASER_VARIANTS}
    for name in LOGS:
        log = CARMEN / f"{name}-corrected.log.gz"
        rec = folder / f"{name}.mcap"
        import_carmen(log, rec)
        reference, _ = octomap_occupied(point_clouds(read_flaser(log)), 0.05)
        for variant, config in LASER_VARIANTS.items():
            result = build_maps(rec, config)
            ours = occupied_centres(result.grids["laser"])
            rows[variant].append((occupancy_iou(ours, reference, 0, 0.05),
                                  occupancy_iou(ours, reference, 1, 0.05)))
            if variant == "default":
                _picture(out / f"{name}.png", name, ours, result.grids["laser"], reference)
                frame = result.report.frame
                print(f"{name}: grid {frame.width} x {frame.height}")
    print(f"\n| options | {' | '.join(LOGS)} | min |")
    print(f"|---|{'---:|' * (len(LOGS) + 1)}")
    for variant, scores in rows.items():
        cells = [f"{a:.3f} / {b:.3f}" for a, b in scores]
        worst = f"{min(a for a, _ in scores):.3f} / {min(b for _, b in scores):.3f}"
        print(f"| {variant} | {' | '.join(cells)} | {worst} |")


def sonar_study(folder: Path, duration: float) -> None:
    print("\n| options | env | swept floor occupied | corridor occupied (0.5 m) | F1 sonar | "
          "F1 laser | F1 fused | MATCH sonar | MATCH fused |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    rows: dict[str, list[tuple[float, ...]]] = {variant: [] for variant in SONAR_VARIANTS}
    for env in ROOMS:
        path = folder / f"{env}-drive.mcap"
        simulate(env, path, seed=1, duration=duration)
        rec = open_recording(path)
        track = rec.poses("/pose/truth")
        xs, ys = track["x"].to_numpy(), track["y"].to_numpy()
        swept_m = robot_radius(rec.rig)
        for variant, config in SONAR_VARIANTS.items():
            result = build_maps(rec, config)
            frame = result.report.frame
            truth = blueprint_on(rec.blueprint, frame)
            sonar = result.grids["sonar"].prob
            swept = path_corridor_share(sonar, truth, frame, xs, ys, swept_m)
            corridor = path_corridor_share(sonar, truth, frame, xs, ys, CORRIDOR_M)
            f1 = {g: occupancy_confusion(result.grids[g].prob, truth)["f1"]
                  for g in ("sonar", "laser", "fused")}
            rows[variant].append((swept, corridor, f1["sonar"], f1["laser"], f1["fused"],
                                  result.match["sonar"], result.match["fused"]))
            print(f"| {variant} | {env} | {swept:.2%} | {corridor:.2%} | {f1['sonar']:.3f} | "
                  f"{f1['laser']:.3f} | {f1['fused']:.3f} | {result.match['sonar']:+.3f} | "
                  f"{result.match['fused']:+.3f} |")
    print(f"\n| options | swept floor occupied {' / '.join(ROOMS)} | corridor occupied (0.5 m) "
          f"{' / '.join(ROOMS)} | F1 sonar | F1 laser | F1 fused | MATCH sonar | MATCH fused |")
    print("|---|---|---|---:|---:|---:|---:|---:|")
    for variant, scores in rows.items():
        swept = " / ".join(f"{row[0]:.2%}" for row in scores)
        corridor = " / ".join(f"{row[1]:.2%}" for row in scores)
        f1s = " | ".join(f"{np.mean([row[k] for row in scores]):.3f}" for k in (2, 3, 4))
        matches = " | ".join(f"{np.mean([row[k] for row in scores]):+.3f}" for k in (5, 6))
        print(f"| {variant} | {swept} | {corridor} | {f1s} | {matches} |")


def _commit() -> str:
    """The checkout's short commit, or "unknown" outside a git checkout."""
    import subprocess

    done = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True, check=False, cwd=Path(__file__).resolve().parent)
    return done.stdout.strip() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/real-data"))
    parser.add_argument("--duration", type=float, default=120.0)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    # the first line of docs/results/real-data.md: this output names the command behind it
    print(f"Written by `uv run python scripts/real_data_study.py --out {args.out}` at commit "
          f"{_commit()}; rerun it to reproduce every number here (its pictures go to --out; "
          "docs/real-data/*.png are the default run's).\n")
    with tempfile.TemporaryDirectory(prefix="dflog-real-data-") as folder:
        carmen_study(args.out, Path(folder))
        sonar_study(Path(folder), args.duration)


if __name__ == "__main__":
    main()
