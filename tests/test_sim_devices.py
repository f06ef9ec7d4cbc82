"""Physics of the simulated laser, sonar and odometry against hand-computed readings."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from dflog.app import cli
from dflog.recording.reader import open_recording
from dflog.world.blueprint import Feature
from dflog.world.rig import LaserSpec, Mount, SonarSpec
from recorders.sim.devices import (
    NO_OBJECT,
    SONAR_MAX_INCHES,
    SONAR_MIN_INCHES,
    STRONG_REFLECTOR,
    UNMEASURABLE,
    WEAK_FAR_REFLECTION,
    WEAK_REFLECTION,
    LaserPhysics,
    Odometry,
    SimulatedLaser,
    SimulatedSonar,
    SonarPhysics,
    laser_accuracy,
    sensor_pose,
    to_scan_ranges,
)
from recorders.sim.world import World

LASER = LaserSpec(name="hokuyo", topic="/scan", frame_id="laser", mount=Mount(0.1, 0.0, 0.0),
                  min_range=0.02, max_range=5.6, first_step=44, last_step=725, front_step=384,
                  steps_per_turn=1024, scan_period=0.028)
SONAR = SonarSpec(name="s4", topic="/sonar/s4", frame_id="sonar_s4", mount=Mount(0.2, 0.0, 0.0),
                  beta=math.radians(15.0), min_range=0.1524, max_range=6.4516)
EXACT_SONAR = SonarPhysics(range_sigma=0.0)
MULTIPATH_SONAR = SonarPhysics(range_sigma=0.0, multipath=True)
NO_STRAYS = LaserPhysics(spurious=0.0)
FRONT = LASER.front_step - LASER.first_step  # index of the straight-ahead step


def wall_at(x: float, material: str = "wall", half_width: float = 50.0) -> Feature:
    """A wall across the x axis at ``x``, ``half_width`` either side."""
    return Feature("segment", material, np.array([[x, -half_width], [x, half_width]]),
                   f"{material}@{x}")


def laser(*features: Feature, physics: LaserPhysics = NO_STRAYS, seed: int = 0,
          thickness: float = 0.0) -> SimulatedLaser:
    return SimulatedLaser(LASER, World.from_features(features, thickness=thickness),
                          np.random.default_rng(seed), physics)


def sonar(*features: Feature, spec: SonarSpec = SONAR, seed: int = 0,
          thickness: float = 0.0, physics: SonarPhysics = EXACT_SONAR) -> SimulatedSonar:
    return SimulatedSonar(spec, World.from_features(features, thickness=thickness),
                          np.random.default_rng(seed), physics)


def step_angles() -> np.ndarray:
    return np.array([LASER.step_angle(s) for s in range(LASER.first_step, LASER.last_step + 1)])


def test_sensor_pose_composes_the_mount() -> None:
    x, y, theta = sensor_pose(1.0, 2.0, np.pi / 2, Mount(0.2, 0.1, 0.3))
    assert (x, y, theta) == pytest.approx((0.9, 2.2, np.pi / 2 + 0.3))


def test_to_scan_ranges_never_turns_an_error_code_into_a_distance() -> None:
    ranges = to_scan_ranges(np.array([0, 1, 2, 7, 18, 19, 20, 1234, 5600]))
    assert ranges.dtype == np.float32
    assert ranges[0] == np.inf
    assert np.isnan(ranges[1:6]).all()
    np.testing.assert_allclose(ranges[6:], [0.020, 1.234, 5.600], rtol=1e-6)


def test_laser_wall_head_on_within_the_datasheet_accuracy() -> None:
    scan = laser(wall_at(2.1)).measure(0.0, 0.0, 0.0)
    assert scan.shape == (682,)
    assert scan.dtype == np.int64
    # The wall is 2.0 m ahead of the laser; step k sees it at 2.0 / cos(angle(k)).
    angles = step_angles()
    ahead = np.abs(angles) < np.radians(60.0)
    truth_mm = 2000.0 / np.cos(angles[ahead])
    error = scan[ahead] - truth_mm
    assert np.all(np.abs(error) <= laser_accuracy(truth_mm / 1000.0) * 1000.0 + 0.5)
    assert error.std() > 2.0  # it is noisy, not exact
    assert abs(scan[FRONT] - 2000) <= 20
    # Steps looking backwards (beyond +-90 deg) see nothing: code 0, never a distance.
    assert np.all(scan[np.abs(angles) > np.radians(91.0)] == NO_OBJECT)


def test_laser_pose_and_mount_move_the_reading() -> None:
    # Robot at (1, 0) facing +y, wall y = 3: the laser (0.1 ahead) is 1.9 m from it.
    world = Feature("segment", "wall", np.array([[-50.0, 3.0], [50.0, 3.0]]), "north")
    scan = laser(world).measure(1.0, 1.0, np.pi / 2)
    assert abs(scan[FRONT] - 1900) <= 19


def test_laser_beyond_range_reads_code_zero() -> None:
    scan = laser(wall_at(7.0)).measure(0.0, 0.0, 0.0)
    assert np.all(scan == NO_OBJECT)


def test_laser_too_close_is_unmeasurable() -> None:
    scan = laser(wall_at(0.11)).measure(0.0, 0.0, 0.0)
    assert scan[FRONT] == UNMEASURABLE


def test_laser_grazing_incidence_reads_weak_reflection() -> None:
    physics = LaserPhysics(grazing_onset=np.radians(10.0), grazing_full=np.radians(20.0),
                           spurious=0.0)
    scan = laser(wall_at(1.1), physics=physics).measure(0.0, 0.0, 0.0)
    angles = np.abs(step_angles())
    hit = angles < np.radians(75.0)  # 1 m / cos(75 deg) = 3.9 m: well within range
    assert np.all(scan[hit & (angles > np.radians(20.0))] == WEAK_REFLECTION)
    assert np.all(scan[angles < np.radians(10.0)] >= 20)
    between = hit & (angles > np.radians(10.5)) & (angles < np.radians(19.5))
    assert 0 < np.count_nonzero(scan[between] == WEAK_REFLECTION) < np.count_nonzero(between)


def test_laser_dark_far_target_reads_weak_code_two() -> None:
    near = laser(wall_at(1.1, "absorbent")).measure(0.0, 0.0, 0.0)
    assert abs(near[FRONT] - 1000) <= 10
    far = laser(wall_at(5.1, "absorbent")).measure(0.0, 0.0, 0.0)
    assert np.all((far == WEAK_FAR_REFLECTION) | (far == NO_OBJECT))
    assert far[FRONT] == WEAK_FAR_REFLECTION


def test_laser_mostly_sees_through_glass() -> None:
    device = laser(wall_at(1.1, "glass"), wall_at(3.1))
    ahead = np.abs(step_angles()) < np.radians(30.0)
    scans = np.array([device.measure(0.0, 0.0, 0.0)[ahead] for _ in range(20)])
    distance = 1000.0 / np.cos(step_angles()[ahead])
    through = np.abs(scans - 3.0 * distance) <= laser_accuracy(3.0 * distance / 1000) * 1000 + 0.5
    on_glass = np.abs(scans - distance) <= laser_accuracy(distance / 1000) * 1000 + 0.5
    weak = scans == WEAK_REFLECTION
    assert np.all(through | on_glass | weak)
    assert 0.85 < through.mean() < 0.95
    assert 0.02 < on_glass.mean() < 0.08
    assert 0.02 < weak.mean() < 0.08


def test_laser_stray_codes() -> None:
    strays = laser(wall_at(2.1), physics=LaserPhysics(spurious=1.0)).measure(0.0, 0.0, 0.0)
    assert set(np.unique(strays)) == {STRONG_REFLECTOR, UNMEASURABLE}


def test_laser_is_deterministic_for_a_seed() -> None:
    world = (wall_at(1.1, "glass"), wall_at(3.1))
    first = laser(*world, physics=LaserPhysics(), seed=5).measure(0.0, 0.0, 0.2)
    again = laser(*world, physics=LaserPhysics(), seed=5).measure(0.0, 0.0, 0.2)
    other = laser(*world, physics=LaserPhysics(), seed=6).measure(0.0, 0.0, 0.2)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_sonar_head_on_wall_in_whole_inches() -> None:
    # 1.2 m from the robot centre = 1.0 m from the transducer = 39.37 in -> 39.
    assert sonar(wall_at(1.2)).measure(0.0, 0.0, 0.0) == 39
    assert sonar(wall_at(1.2, "glass")).measure(0.0, 0.0, 0.0) == 39
    # Quantisation: 50.4 and 49.6 inches both read 50.
    assert sonar(wall_at(0.2 + 50.4 * 0.0254)).measure(0.0, 0.0, 0.0) == 50
    assert sonar(wall_at(0.2 + 49.6 * 0.0254)).measure(0.0, 0.0, 0.0) == 50


def test_sonar_returns_the_nearest_echo_inside_the_cone() -> None:
    # A 10 cm plate 0.8 m away at 12 deg off the axis, square to that bearing, before a wall 2 m
    # away: inside a 15 deg cone it is the nearest echo (31.5 in -> 31). The plate spans
    # 12 +- 3.6 deg, so an 8 deg cone misses it and hears the wall.
    bearing = math.radians(12.0)
    centre = np.array([0.2, 0.0]) + 0.8 * np.array([math.cos(bearing), math.sin(bearing)])
    across = 0.05 * np.array([-math.sin(bearing), math.cos(bearing)])
    plate = Feature("segment", "obstacle", np.array([centre - across, centre + across]), "plate")
    assert sonar(plate, wall_at(2.2)).measure(0.0, 0.0, 0.0) == 31
    narrow = SonarSpec(**{**SONAR.__dict__, "beta": math.radians(8.0)})
    assert sonar(plate, wall_at(2.2), spec=narrow).measure(0.0, 0.0, 0.0) == 79  # 2 m = 78.7 in


def test_sonar_oblique_wall_echoes_from_the_nearest_non_specular_ray() -> None:
    # A wall 1 m from the transducer whose normal is 45 deg off the axis: the cone's rays meet it
    # at 30..60 deg incidence; only those within the 35 deg critical angle echo, the nearest of
    # which is the 15 deg edge ray: 1 / cos(30 deg) = 1.1547 m = 45.46 in -> 45.
    def oblique(normal_deg: float) -> Feature:
        normal = math.radians(normal_deg)
        foot = np.array([0.2, 0.0]) + np.array([math.cos(normal), math.sin(normal)])
        along = 20.0 * np.array([-math.sin(normal), math.cos(normal)])
        return Feature("segment", "wall", np.array([foot - along, foot + along]), "oblique")

    assert sonar(oblique(45.0)).measure(0.0, 0.0, 0.0) == 45
    # Normal 55 deg off the axis: every ray meets it beyond 35 deg -> specular miss, no echo.
    assert sonar(oblique(55.0)).measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES


def test_sonar_absorbent_surface_returns_nothing_and_hides_what_is_behind() -> None:
    assert sonar(wall_at(1.2, "absorbent")).measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES
    assert sonar(wall_at(1.2, "absorbent"), wall_at(2.2)).measure(0.0, 0.0, 0.0) \
        == SONAR_MAX_INCHES


def test_sonar_limits() -> None:
    assert sonar(wall_at(0.25)).measure(0.0, 0.0, 0.0) == SONAR_MIN_INCHES  # 2 in reads 6
    assert sonar().measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES
    assert sonar(wall_at(7.0)).measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES  # beyond 254 in


def test_sonar_noise_is_deterministic_for_a_seed() -> None:
    world = World.from_features([wall_at(0.2 + 40.5 * 0.0254)])  # on a rounding boundary
    def readings(seed: int) -> list[int]:
        device = SimulatedSonar(SONAR, world, np.random.default_rng(seed))
        return [device.measure(0.0, 0.0, 0.0) for _ in range(50)]

    assert readings(1) == readings(1)
    assert {40, 41} <= set(readings(1)) <= {39, 40, 41, 42}


def test_odometry_without_noise_tracks_the_truth() -> None:
    odometry = Odometry((1.0, 2.0, 0.5), np.random.default_rng(0), translation_sigma=0.0,
                        heading_sigma_per_metre=0.0, heading_sigma_per_radian=0.0)
    for pose in [(1.5, 2.0, 0.5), (1.5, 2.0, 2.0), (1.5, 3.0, 2.0)]:
        assert odometry.update(pose) == pytest.approx(pose)


def test_odometry_drift_grows_with_distance_and_turn() -> None:
    rng = np.random.default_rng(11)
    ends = []
    for _ in range(300):
        odometry = Odometry((0.0, 0.0, 0.0), rng, translation_sigma=0.02,
                            heading_sigma_per_metre=0.0, heading_sigma_per_radian=0.05)
        for step in range(1, 51):  # 1 m straight in 2 cm steps
            odometry.update((step * 0.02, 0.0, 0.0))
        for step in range(1, 21):  # then 1 rad on the spot
            end = odometry.update((1.0, 0.0, step * 0.05))
        ends.append(end)
    ends = np.array(ends)
    assert ends[:, 0].std() == pytest.approx(0.02, rel=0.2)  # 0.02 m per sqrt(m) over 1 m
    assert (ends[:, 2] - 1.0).std() == pytest.approx(0.05, rel=0.2)  # 0.05 rad per sqrt(rad)
    assert abs(ends[:, 0].mean() - 1.0) < 0.005


def test_laser_reads_the_folded_path_of_a_mirror_and_sonar_its_surface() -> None:
    # A mirror 1.1 m ahead of the robot, a wall 2 m behind it, the laser mounted m ahead of the
    # centre: the beam straight ahead bounces back and reads (1.1 - m) + 3.1 m, the virtual
    # image of the wall behind the mirror.
    folded = 1.1 - LASER.mount.x + 3.1
    scan = laser(wall_at(1.1, "mirror"), wall_at(-2.0)).measure(0.0, 0.0, 0.0)
    assert abs(scan[FRONT] - 1000 * folded) <= laser_accuracy(folded) * 1000 + 0.5
    # Nothing behind the robot within range: the folded beam finds nothing (no object).
    assert laser(wall_at(1.1, "mirror")).measure(0.0, 0.0, 0.0)[FRONT] == NO_OBJECT
    # The sonar hears the mirror's hard surface like a wall.
    assert sonar(wall_at(1.2, "mirror")).measure(0.0, 0.0, 0.0) \
        == round((1.2 - SONAR.mount.x) / 0.0254)


def test_thick_glass_is_passed_whole_or_read_on_its_near_face() -> None:
    # A 0.1 m pane on x = 1.1 (faces 1.05 and 1.15) before a 0.1 m wall on x = 3.1 (face 3.05),
    # the laser 0.1 m ahead of the centre: a ray either reads the near face, 0.95 m / cos, or a
    # weak code, or passes the whole pane (one draw, both faces) to the wall, 2.95 m / cos. No
    # ray stops at the far face of the glass, 1.05 m / cos.
    device = laser(wall_at(1.1, "glass"), wall_at(3.1), thickness=0.1)
    ahead = np.abs(step_angles()) < np.radians(30.0)
    scans = np.array([device.measure(0.0, 0.0, 0.0)[ahead] for _ in range(20)])
    secant = 1.0 / np.cos(step_angles()[ahead])

    def reads(metres: np.ndarray) -> np.ndarray:
        return np.abs(scans - 1000 * metres) <= laser_accuracy(metres) * 1000 + 0.5

    through, on_glass, weak = reads(2.95 * secant), reads(0.95 * secant), scans == WEAK_REFLECTION
    assert np.all(through | on_glass | weak)
    assert not reads(1.05 * secant).any()
    assert 0.85 < through.mean() < 0.95
    assert 0.02 < on_glass.mean() < 0.08


def test_thick_surfaces_echo_and_mirror_from_their_faces() -> None:
    # The sonar hears a 0.1 m glass pane on x = 1.2 at its face 1.15: 0.95 m from the transducer
    # = 37.4 in -> 37.
    assert sonar(wall_at(1.2, "glass"), thickness=0.1).measure(0.0, 0.0, 0.0) == 37
    # A 0.1 m mirror on x = 1.1 folds the beam at its face 1.05 back to the face -1.95 of the
    # wall on x = -2: 0.95 m out and 3.0 m back.
    folded = 0.95 + 3.0
    scan = laser(wall_at(1.1, "mirror"), wall_at(-2.0), thickness=0.1).measure(0.0, 0.0, 0.0)
    assert abs(scan[FRONT] - 1000 * folded) <= laser_accuracy(folded) * 1000 + 0.5


def unit(degrees: float) -> np.ndarray:
    return np.array([math.cos(math.radians(degrees)), math.sin(math.radians(degrees))])


def grazing_fold(folded: float, first: str = "wall", plate: str = "obstacle",
                 plate_tilt_deg: float = 0.0) -> tuple[Feature, Feature]:
    """A long wall the sonar's axis meets at 60 deg incidence, and a 0.2 m plate its specular
    reflection meets head-on ``folded`` metres after the bounce (unless ``plate_tilt_deg``).

    The transducer S = (0.2, 0) looks along +x. The wall passes through P = (1.2, 0) at -30 deg,
    its normal at 60 deg: the cone's rays (-15..15 deg) meet it at 60 - alpha = 45..75 deg
    incidence, all beyond the 35 deg critical angle, so none echoes directly. The axis ray
    mirrored about the wall leaves P at 2 (-30) - 0 = -60 deg and meets the plate, square to
    -60 deg, at Q = P + folded (cos -60, sin -60). The plate is seen from S at -16..-23 deg,
    outside the cone, so only the folded rays reach it.
    """
    p = np.array([1.2, 0.0])
    wall = Feature("segment", first, np.array([p - 20.0 * unit(-30.0), p + 20.0 * unit(-30.0)]),
                   "grazed")
    q = p + folded * unit(-60.0)
    along = 0.1 * unit(30.0 + plate_tilt_deg)
    return wall, Feature("segment", plate, np.array([q - along, q + along]), "plate")


@pytest.mark.parametrize("first", ["wall", "glass", "mirror", "obstacle"])
def test_sonar_multipath_reads_the_folded_path_off_a_grazed_surface(first: str) -> None:
    # |SP| = 1.0 m, |PQ| = 0.5 m. The echo from Q retraces Q -> P -> S, a round trip of
    # 2 (1.0 + 0.5) m, so the reading is 1.5 m = 59.06 in -> 59. The other rays that reach the
    # plate are the lines from S's image in the wall (0.7, 0.866) to the plate at alpha off its
    # normal: 1.5 / cos(alpha) m, longer; the axis ray's fold is the nearest echo.
    world = grazing_fold(0.5, first)
    assert sonar(*world, physics=MULTIPATH_SONAR).measure(0.0, 0.0, 0.0) == 59
    # Without multipath every ray grazes the wall and is lost: no echo.
    assert sonar(*world).measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES


def test_sonar_multipath_stays_within_the_range() -> None:
    # |SP| + |PQ| = 1.0 + 5.2 = 6.2 m = 244.09 in -> 244, inside the EZ1's 254 in (6.4516 m);
    # 1.0 + 5.5 = 6.5 m is beyond it: no echo.
    assert sonar(*grazing_fold(5.2), physics=MULTIPATH_SONAR).measure(0.0, 0.0, 0.0) == 244
    assert sonar(*grazing_fold(5.5), physics=MULTIPATH_SONAR).measure(0.0, 0.0, 0.0) \
        == SONAR_MAX_INCHES


def test_sonar_multipath_needs_a_second_surface_that_echoes() -> None:
    # An absorbent plate at Q returns nothing.
    assert sonar(*grazing_fold(0.5, plate="absorbent"),
                 physics=MULTIPATH_SONAR).measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES
    # A plate turned 50 deg meets the folded rays that reach it (alpha within 2.25 deg of the
    # axis) at 50 -+ alpha deg incidence: it would send them on specularly a second time, which
    # is not followed.
    assert sonar(*grazing_fold(0.5, plate_tilt_deg=-50.0),
                 physics=MULTIPATH_SONAR).measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES
    # An absorbent first surface swallows the ray: nothing to fold.
    assert sonar(*grazing_fold(0.5, first="absorbent"),
                 physics=MULTIPATH_SONAR).measure(0.0, 0.0, 0.0) == SONAR_MAX_INCHES


def test_sonar_multipath_leaves_direct_echoes_and_the_noise_as_they_were() -> None:
    # The 45 deg oblique wall: the rays at 30..35 deg incidence echo directly, the nearest at
    # 1 / cos(30 deg) = 1.1547 m = 45.46 in -> 45; its grazing rays fold away into nothing.
    normal = unit(45.0)
    foot = np.array([0.2, 0.0]) + normal
    oblique = Feature("segment", "wall", np.array([foot - 20.0 * unit(135.0),
                                                   foot + 20.0 * unit(135.0)]), "oblique")
    assert sonar(oblique, physics=MULTIPATH_SONAR).measure(0.0, 0.0, 0.0) == 45
    # Head on, with timing noise: multipath draws nothing of its own, so where every reading
    # has its direct echo a seed gives the same readings with it on or off.
    world = World.from_features([wall_at(0.2 + 40.5 * 0.0254)])

    def readings(physics: SonarPhysics) -> list[int]:
        device = SimulatedSonar(SONAR, world, np.random.default_rng(3), physics)
        return [device.measure(0.0, 0.0, 0.0) for _ in range(30)]

    assert readings(SonarPhysics(multipath=True)) == readings(SonarPhysics())


def test_cli_sonar_multipath_is_recorded_in_the_session(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    on, off = tmp_path / "on.mcap", tmp_path / "off.mcap"
    assert cli.main(["simulate", "env1", "--out", str(on), "--duration", "1",
                     "--sonar-multipath"]) == 0
    assert "  sonar multipath: on\n" in capsys.readouterr().out
    assert cli.main(["simulate", "env1", "--out", str(off), "--duration", "1"]) == 0
    assert open_recording(on).session["sonar_multipath"] == "true"
    assert "sonar_multipath" not in open_recording(off).session
