"""The shipped rig descriptions (see docs/rig.md for the format), package data of this package."""

from dflog.world.files import package_path

PAPER_ROBOT = package_path(__name__, "paper-robot.toml")  # the paper's robot, real ports
EMULATED = package_path(__name__, "emulated.toml")  # the same robot on device emulators
