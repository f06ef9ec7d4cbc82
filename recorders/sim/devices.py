"""Physics of the simulated devices: the Hokuyo laser, the MaxSonar EZ1 sonars, odometry.

Each device measures the World from a robot pose and reports what the real device would send:
the laser millimetres per step with SCIP error codes, a sonar whole inches as in its ``R###``
line. Every random draw comes from the ``numpy.random.Generator`` the device was given, so a seed
fixes every reading. The emulators (pseudo-terminal devices) reuse these classes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from dflog.world.se2 import compose, wrap_angle
from recorders.sim.world import ABSORBENT, GLASS, MIRROR, NO_MATERIAL, World

if TYPE_CHECKING:
    from dflog.world.rig import LaserSpec, Mount, SensorSpec, SonarSpec

# SCIP 2.0: any value below 20 is an error code, never a distance.
SCIP_ERROR_LIMIT_MM = 20
NO_OBJECT = 0  # no object within range
WEAK_REFLECTION = 1  # weak reflection: grazing incidence
WEAK_FAR_REFLECTION = 2  # weak reflection: dark target far away
STRONG_REFLECTOR = 18
UNMEASURABLE = 19

# MaxSonar EZ1: R### in whole inches, 6..254; closer targets read 6, no echo reads 254.
METRES_PER_INCH = 0.0254
SONAR_MIN_INCHES = 6
SONAR_MAX_INCHES = 254


def sensor_pose(x: float, y: float, theta: float, mount: Mount) -> tuple[float, float, float]:
    """World pose of a sensor mounted at ``mount`` (base_link frame) on a robot at (x, y, theta)."""
    return compose((x, y, theta), mount)


def laser_accuracy(distance: np.ndarray) -> np.ndarray:
    """The UBG-04LX-F01 accuracy (m) per its datasheet: +-10 mm up to 1 m, +-1 % beyond."""
    return np.where(distance <= 1.0, 0.010, 0.01 * distance)


def to_scan_ranges(millimetres: np.ndarray) -> np.ndarray:
    """LaserScan ranges (float32 metres) of Hokuyo step values, per REP 117: code 0 (no object
    within range) becomes +inf, every other error code NaN; an error code is never a distance."""
    mm = np.asarray(millimetres)
    metres = mm.astype(np.float32) / np.float32(1000.0)
    invalid = mm < SCIP_ERROR_LIMIT_MM
    metres[invalid] = np.where(mm[invalid] == NO_OBJECT, np.float32(np.inf), np.float32(np.nan))
    return metres


def specular_bounce(world: World, x: float, y: float, angle: float, distance: float,
                    segment: int) -> tuple[float, float, float]:
    """Where a ray from (x, y) at world-frame ``angle`` goes on after it hit ``segment`` of
    ``world`` ``distance`` metres away and reflected specularly: the hit point and the mirrored
    direction (x_hit, y_hit, angle). The angle of reflection equals the angle of incidence: the
    ray's component along the surface is kept and its component along the normal reversed."""
    ax, ay, bx, by = world.segments[segment]
    tx, ty = bx - ax, by - ay
    norm = np.hypot(tx, ty)
    tx, ty = tx / norm, ty / norm
    dx, dy = np.cos(angle), np.sin(angle)
    along = dx * tx + dy * ty
    reflected = np.arctan2(2.0 * along * ty - dy, 2.0 * along * tx - dx)
    return x + distance * dx, y + distance * dy, reflected


class _MountedDevice:
    """A sensor of the rig measuring ``world`` from where it is mounted; every random draw comes
    from ``rng``."""

    def __init__(self, spec: SensorSpec, world: World, rng: np.random.Generator) -> None:
        self.spec = spec
        self.world = world
        self.rng = rng

    def sensor_pose(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        """World pose of the sensor on a robot at (x, y, theta)."""
        return sensor_pose(x, y, theta, self.spec.mount)


@dataclass(frozen=True)
class LaserPhysics:
    """How surfaces look to the laser (probabilities per ray)."""

    glass_transmission: float = 0.9  # a ray passes through a window...
    glass_weak: float = 0.05  # ...or reads a weak-reflection code; otherwise it hits the glass
    grazing_onset: float = np.radians(70.0)  # weak-reflection probability rises from 0 here...
    grazing_full: float = np.radians(88.0)  # ...to 1 here
    dark_onset: float = 2.0  # metres: absorbent (dark) targets start reading weak here...
    dark_full: float = 4.5  # ...and always do from here
    spurious: float = 2e-4  # chance of a stray code 18 or 19 on any step


class SimulatedLaser(_MountedDevice):
    """A Hokuyo UBG-04LX-F01 scanning the world.

    Glass mostly lets the beam through (``LaserPhysics``); a mirror reflects it specularly once,
    so the laser reads the length of the folded path: the virtual image of what the mirror
    faces, behind the mirror (a second mirror on the way is passed through, not bounced off).

    Steps first_step..last_step at angle(step) = (step - front_step) * 2 pi / steps_per_turn,
    counter-clockwise from the sensor's x axis.
    """

    spec: LaserSpec

    def __init__(self, spec: LaserSpec, world: World, rng: np.random.Generator,
                 physics: LaserPhysics | None = None) -> None:
        super().__init__(spec, world, rng)
        self.physics = physics or LaserPhysics()
        steps = np.arange(spec.first_step, spec.last_step + 1)
        self.step_angles = (steps - spec.front_step) * (2.0 * np.pi / spec.steps_per_turn)

    def measure(self, x: float, y: float, theta: float) -> np.ndarray:
        """One scan from robot pose (x, y, theta): int64 mm per step, values < 20 error codes.

        The whole scan is taken from this one pose: during a 28 ms scan at 0.3 m/s the robot
        moves 8 mm, below the laser's accuracy.
        """
        spec, physics, rng = self.spec, self.physics, self.rng
        sx, sy, stheta = self.sensor_pose(x, y, theta)
        angles = stheta + self.step_angles
        # Cast a little beyond the maximum so that noise can push a far hit out of range.
        reach = spec.max_range * 1.05
        hits = self.world.cast(sx, sy, angles, reach)
        distance, material, incidence = hits.distance, hits.material, hits.incidence
        segment = hits.segment
        n = len(angles)

        on_glass = material == GLASS
        glass_draw = rng.random(n)
        passes = on_glass & (glass_draw < physics.glass_transmission)
        glass_weak = on_glass & ~passes & (glass_draw < physics.glass_transmission
                                           + physics.glass_weak)
        if passes.any():  # what lies behind the window
            behind = self.world.cast(sx, sy, angles[passes], reach, skip=(GLASS,))
            distance[passes] = behind.distance
            material[passes] = behind.material
            incidence[passes] = behind.incidence
            segment[passes] = behind.segment
        for i in np.flatnonzero(material == MIRROR):  # one specular bounce (draws nothing)
            self._bounce(i, sx, sy, angles[i], segment[i], reach, distance, material, incidence)

        hit = material != NO_MATERIAL
        accuracy = laser_accuracy(np.where(hit, distance, 0.0))
        noise = np.clip(rng.normal(0.0, accuracy / 2.0), -accuracy, accuracy)
        reading = np.rint(np.where(hit, distance + noise, 0.0) * 1000.0).astype(np.int64)
        in_range = hit & (reading <= round(spec.max_range * 1000.0))
        mm = np.where(in_range, reading, NO_OBJECT)
        mm[in_range & (reading < SCIP_ERROR_LIMIT_MM)] = UNMEASURABLE  # too close to measure

        grazing = np.clip((incidence - physics.grazing_onset)
                          / (physics.grazing_full - physics.grazing_onset), 0.0, 1.0)
        dark = np.clip((distance - physics.dark_onset)
                       / (physics.dark_full - physics.dark_onset), 0.0, 1.0)
        dark = np.where(material == ABSORBENT, dark, 0.0)
        weak_draw = rng.random(n)
        measured = mm >= SCIP_ERROR_LIMIT_MM
        mm[measured & (weak_draw < np.nan_to_num(grazing))] = WEAK_REFLECTION
        mm[measured & (weak_draw >= 1.0 - dark)] = WEAK_FAR_REFLECTION
        mm[glass_weak] = WEAK_REFLECTION

        stray = rng.random(n) < physics.spurious
        mm[stray] = np.where(rng.random(n)[stray] < 0.5, STRONG_REFLECTOR, UNMEASURABLE)
        return mm


    def _bounce(self, i: int, sx: float, sy: float, angle: float, segment: int, reach: float,
                distance: np.ndarray, material: np.ndarray, incidence: np.ndarray) -> None:
        """Ray ``i`` hit a mirror: continue it, reflected about the mirror's line, from the hit."""
        hx, hy, reflected = specular_bounce(self.world, sx, sy, angle, distance[i], segment)
        after = self.world.cast(hx, hy, np.array([reflected]), reach - distance[i],
                                skip=(MIRROR,))
        distance[i] += after.distance[0]
        material[i], incidence[i] = after.material[0], after.incidence[0]


@dataclass(frozen=True)
class SonarPhysics:
    """How the EZ1's wide beam meets surfaces.

    Every surface but an absorbent one is hard and smooth to a 42 kHz wave (wall, obstacle,
    glass, mirror alike): met below the critical incidence it scatters part of the sound back
    to the transducer (an echo), met beyond it it reflects the sound specularly away.
    ``multipath`` follows such a specular ray for one bounce (see ``SimulatedSonar``).
    """

    rays: int = 41  # rays sampled evenly over the cone [-beta, beta]
    critical_incidence: float = np.radians(35.0)  # beyond it a smooth surface echoes elsewhere
    range_sigma: float = 0.01  # metres of timing noise before the 1-inch quantisation
    multipath: bool = False  # a grazing ray's specular reflection may echo off a second surface


class SimulatedSonar(_MountedDevice):
    """An LV-MaxSonar-EZ1: the nearest echo within its cone of half-angle beta.

    Every ray of the cone that meets a reflecting surface (wall, obstacle, glass, mirror) at an
    incidence below the critical angle echoes; the reading is the nearest such echo, which is
    why a wide beam thickens and doubles boundaries. Absorbent surfaces return nothing from that
    ray, and neither does a reflecting surface met beyond the critical angle: it sends the ray
    on specularly.

    Multipath (``SonarPhysics.multipath``): a ray sent on specularly from P is followed, mirrored
    about P's surface, to the next surface Q. If Q echoes (reflecting, met below the critical
    angle), its echo retraces Q -> P -> S to the transducer at S: a round trip of
    2 (|SP| + |PQ|), so the ray reads |SP| + |PQ|, farther than the surface at P. A ray Q sends
    on specularly again is lost (one bounce only), as is a folded path longer than the range.
    The bounce costs no echo: air's acoustic impedance is thousands of times below a solid's, so
    a hard surface reflects nearly all the sound, and the longer path is what weakens the echo,
    which the range limit covers. Multipath draws nothing of its own; a reading it gives an echo
    where there was none draws that echo's timing noise, as every echo does. Off (the default),
    the readings are those of the direct echoes alone, draw for draw.
    """

    spec: SonarSpec

    def __init__(self, spec: SonarSpec, world: World, rng: np.random.Generator,
                 physics: SonarPhysics | None = None) -> None:
        super().__init__(spec, world, rng)
        self.physics = physics or SonarPhysics()
        self.cone = np.linspace(-spec.beta, spec.beta, self.physics.rays)
        self.reach = min(spec.max_range, SONAR_MAX_INCHES * METRES_PER_INCH)

    def measure(self, x: float, y: float, theta: float) -> int:
        """One reading from robot pose (x, y, theta): whole inches, 6..254 (254: no echo)."""
        sx, sy, stheta = self.sensor_pose(x, y, theta)
        angles = stheta + self.cone
        hits = self.world.cast(sx, sy, angles, self.reach)
        critical = self.physics.critical_incidence
        reflecting = (hits.material != NO_MATERIAL) & (hits.material != ABSORBENT)
        echoes = hits.distance[reflecting & (hits.incidence <= critical)]
        if self.physics.multipath:  # the rays a reflecting surface sent on specularly
            folded = [self._folded_echo(sx, sy, angles[i], hits.distance[i], hits.segment[i])
                      for i in np.flatnonzero(reflecting & (hits.incidence > critical))]
            echoes = np.append(echoes, folded)
        nearest = echoes.min(initial=np.inf)
        if not np.isfinite(nearest):
            return SONAR_MAX_INCHES
        distance = nearest + self.rng.normal(0.0, self.physics.range_sigma)
        inches = int(np.rint(distance / METRES_PER_INCH))
        return min(max(inches, SONAR_MIN_INCHES), SONAR_MAX_INCHES)

    def _folded_echo(self, sx: float, sy: float, angle: float, first: float,
                     segment: int) -> float:
        """The reading (m) of a ray that reflected specularly off ``segment`` at ``first`` metres:
        |SP| + |PQ| when the next surface Q echoes within the range, +inf when nothing does."""
        hx, hy, reflected = specular_bounce(self.world, sx, sy, angle, first, segment)
        after = self.world.cast(hx, hy, np.array([reflected]), self.reach - first)
        if (after.material[0] in (NO_MATERIAL, ABSORBENT)
                or after.incidence[0] > self.physics.critical_incidence):
            return np.inf
        return first + after.distance[0]


class Odometry:
    """Wheel odometry that drifts: it integrates the true motion with noise whose variance grows
    with the distance driven and the angle turned (a random walk, deterministic from the rng)."""

    def __init__(self, start: tuple[float, float, float], rng: np.random.Generator, *,
                 translation_sigma: float = 0.01, heading_sigma_per_metre: float = 0.005,
                 heading_sigma_per_radian: float = 0.01) -> None:
        """Sigmas are the standard deviations after one metre driven (m and rad per sqrt m) and
        one radian turned (rad per sqrt rad)."""
        self.rng = rng
        self.translation_sigma = translation_sigma
        self.heading_sigma_per_metre = heading_sigma_per_metre
        self.heading_sigma_per_radian = heading_sigma_per_radian
        self._true = np.array(start, np.float64)
        self.pose = np.array(start, np.float64)

    def update(self, true_pose: tuple[float, float, float]) -> tuple[float, float, float]:
        """Integrate the true motion since the last call; return the odometry pose (x, y, theta)."""
        x0, y0, theta0 = self._true
        x1, y1, theta1 = true_pose
        dx, dy = x1 - x0, y1 - y0
        distance = float(np.hypot(dx, dy))
        turn = wrap_angle(theta1 - theta0)
        # Direction of travel in the robot frame (0 forwards, pi backwards).
        bearing = float(np.arctan2(dy, dx) - theta0) if distance > 0.0 else 0.0
        noisy_distance = distance + self.rng.normal(0.0, self.translation_sigma
                                                    * np.sqrt(distance))
        noisy_turn = turn + self.rng.normal(0.0, np.sqrt(
            self.heading_sigma_per_metre**2 * distance
            + self.heading_sigma_per_radian**2 * abs(turn)))
        heading = self.pose[2] + bearing + noisy_turn / 2.0
        self.pose += (noisy_distance * np.cos(heading), noisy_distance * np.sin(heading),
                      noisy_turn)
        self._true = np.array(true_pose, np.float64)
        return float(self.pose[0]), float(self.pose[1]), float(self.pose[2])
