"""The shipped rig descriptions (see docs/rig.md for the format)."""

from pathlib import Path

PAPER_ROBOT = Path(__file__).resolve().parent / "paper-robot.toml"  # the paper's robot, real ports
EMULATED = PAPER_ROBOT.with_name("emulated.toml")  # the same robot on device emulators
