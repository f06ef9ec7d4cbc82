"""Sonar rings a bag carries without their geometry: RosAria's point cloud with sonars switched
off, and p2os's ``SonarArray`` of bare ranges.

**Disabled sonars.** RosAria publishes a sonar that is switched off as the point (0, 0, 0) of
its cloud (a Pioneer 3-DX whose rear array is off: points 9-16). Such a point is no reading: it
is skipped and counted, and the sonars it came from are noted once.

**The built-in ring that fits.** A cloud with no ``--rig`` is matched against the built-in rigs
of as many sonars (``dflog rigs``: the Pioneer rings of ARIA's parameter files): a ring fits when
every point that is not at the origin lies on its sonar's ray, within ``FIT_TOLERANCE_M`` of the
sonar's axis and not behind the transducer, and at least one point does. The first that fits
gives the mounts (the true ones, not the fitted rays' feet), and a note says so; a cloud that
fits none is placed by its points as before (``rosbag.fit_ring``).

**SonarArray.** ``p2os_msgs/SonarArray`` (``std_msgs/Header header``, ``int32 ranges_count``,
``float64[] ranges``; the same in the ROS 2 port of p2os) holds one range per sonar, in metres,
in ARIA's order, and nothing about where the sonars are: it needs a rig (a built-in one or a
file) whose sonars, besides those of the bag's Range topics, are as many as its ranges.
"""

from __future__ import annotations

import numpy as np

from dflog.errors import DflogError
from dflog.world.rig import SonarSpec, load_rig
from dflog.world.robots import builtin_names

FIT_TOLERANCE_M = 0.02  # RosAria places each point from ARIA's own geometry: well within this
SONAR_ARRAY_TYPE = "p2os_msgs/SonarArray"


def at_origin(raw: np.ndarray) -> np.ndarray:
    """Which points (n, 2, the cloud's own frame) are exactly the origin: a disabled sonar."""
    return (raw[..., 0] == 0.0) & (raw[..., 1] == 0.0)


def fitting_rings(points: np.ndarray) -> list[tuple[str, tuple[SonarSpec, ...]]]:
    """The built-in rigs whose sonars ``points`` (messages, sonars, 2; base frame; NaN where a
    sonar is disabled) fit, as (name, sonars), in ``dflog rigs`` order."""
    found = []
    for name in builtin_names():
        sonars = load_rig(name).sonars
        if len(sonars) == points.shape[1] and _fits(points, sonars):
            found.append((name, sonars))
    return found


def _fits(points: np.ndarray, sonars: tuple[SonarSpec, ...]) -> bool:
    mounts = np.array([(s.mount.x, s.mount.y) for s in sonars])
    axes = np.array([(np.cos(s.mount.yaw), np.sin(s.mount.yaw)) for s in sonars])
    offset = points - mounts  # (messages, sonars, 2)
    along = np.sum(offset * axes, axis=-1)
    across = np.abs(offset[..., 0] * axes[:, 1] - offset[..., 1] * axes[:, 0])
    seen = np.isfinite(along)
    return bool(seen.any() and np.all(across[seen] <= FIT_TOLERANCE_M)
                and np.all(along[seen] >= -FIT_TOLERANCE_M))


def array_sonars(topic: str, count: int, sonars: tuple[SonarSpec, ...],
                 rig_name: str | None) -> tuple[SonarSpec, ...]:
    """The rig's sonars a SonarArray of ``count`` ranges on ``topic`` reads (``sonars``: the
    rig's that no Range topic reads); refused in one line without a rig or with another count."""
    if rig_name is None:
        raise DflogError(f"{topic}: a {SONAR_ARRAY_TYPE} holds ranges without the sonars' "
                         f"geometry: give the ring with --rig (a built-in rig: "
                         f"{', '.join(builtin_names())}; or a rig file)")
    if len(sonars) != count:
        raise DflogError(f"{topic}: a {SONAR_ARRAY_TYPE} of {count} ranges, but rig "
                         f"{rig_name!r} has {len(sonars)} sonars besides the Range topics' "
                         f"ones: give the rig of the robot that recorded it")
    return sonars


def array_ranges(ranges: np.ndarray) -> np.ndarray:
    """A SonarArray's ranges as readings (m): a range of zero or less is invalid (NaN); the
    build tells a no-echo by the rig's maximum range."""
    readings = np.asarray(ranges, dtype=np.float64).copy()
    readings[~(readings > 0)] = np.nan
    return readings
