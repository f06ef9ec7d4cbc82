"""Run the emulators a rig asks for, driven by the simulator's world and a trajectory.

A rig marks an emulated device by a transport port ``emulator:<name>``; its ``[emulation]``
table says what the devices see::

    [emulation]
    environment = "env1"      # a shipped environment or a blueprint path
    trajectory = "path"       # "path" (continuous, back and forth) or "stations"
    seed = 1
    rate_scale = 1.0          # 10 = every device ten times faster
    duration_s = 3600.0       # how long the trajectory lasts (then the robot stands still)
    [emulation.laser]         # options of the SCIP 2.0 device
    start_mode = "scip1.1"    # "scip2" | "scip1.1" | "time_adjust" | "streaming"
    clock_start_ms = 0        # e.g. 16770000 to see the 24-bit timer wrap
    clock_drift_ppm = 0.0
    [emulation.faults]        # FaultPlan keys, applied to every device
    flip_every = 0

Each emulated device sits behind ``<directory>/<name>``, a link to its pseudo-terminal that
survives unplugs. ``python -m recorders.emulators.runner RIG`` runs them in a process of their
own (what ``dflog record`` does, so the recorder's CPU time is its own; the recorder's side is
:mod:`recorders.emulators.process`).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import signal
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from dflog.errors import DflogError
from dflog.world.blueprint import Blueprint
from dflog.world.environments import environment_blueprint
from dflog.world.rig import Rig, load_rig
from recorders.drivers.maxsonar import sonar_wiring
from recorders.emulators.device import EmulatedDevice, FaultPlan
from recorders.emulators.maxsonar import DirectSonarEmulator, MuxSonarEmulator
from recorders.emulators.odometry import OdometryBoardEmulator
from recorders.emulators.options import EMULATOR_PORT, emulated_name, emulation_options
from recorders.emulators.pty import PtyPort
from recorders.emulators.scip2 import Scip2Emulator
from recorders.sim.devices import Odometry, SimulatedLaser, SimulatedSonar
from recorders.sim.motion import Motion, follow_path, stop_and_go
from recorders.sim.world import World

TRAJECTORY_HOURS = 1.0  # a continuous drive goes back and forth along the path this long


def emulation_blueprint(rig: Rig) -> Blueprint:
    """The blueprint of the environment the rig's emulators see."""
    return environment_blueprint(emulation_options(rig).get("environment", "env1"))[0]


def emulation_metadata(rig: Rig, blueprint: Blueprint) -> dict[str, str]:
    """Session metadata describing the emulated world (str -> str)."""
    options = emulation_options(rig)
    return {"environment": blueprint.name,
            "emulation.trajectory": str(options.get("trajectory", "path")),
            "emulation.seed": str(options.get("seed", 1)),
            "emulation.rate_scale": str(options.get("rate_scale", 1.0))}


class EmulatorSet:
    """The emulated devices of one rig, all in this process (a thread each)."""

    def __init__(self, rig: Rig, directory: Path | None = None,
                 rate_scale: float | None = None,
                 faults: dict[str, float] | None = None) -> None:
        """``rate_scale`` and ``faults`` (FaultPlan keys) override the rig's [emulation]."""
        options = emulation_options(rig)
        if rate_scale is not None and not 0 < rate_scale < math.inf:
            raise DflogError(f"rate scale {rate_scale}: expected a positive factor "
                             "(10 = ten times the real rates)")
        self.rig = rig
        self.blueprint = emulation_blueprint(rig)
        self._own_directory = directory is None
        self.directory = Path(directory or tempfile.mkdtemp(prefix="dflog-emulators-"))
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise DflogError(f"{self.directory}: cannot make the folder for the device links "
                             f"({error.strerror}); expected a folder or a new name") from None
        self.rate_scale = float(rate_scale if rate_scale is not None
                                else options.get("rate_scale", 1.0))
        seed = options.get("seed", 1)
        streams = np.random.SeedSequence(seed).spawn(3 + len(rig.sonars))
        motion_rng, odometry_rng, laser_rng, *sonar_rngs = (np.random.default_rng(s)
                                                            for s in streams)
        self.motion = self._motion(options, motion_rng)
        world = World.from_blueprint(self.blueprint)
        plan = FaultPlan.from_table({**options.get("faults", {}), **(faults or {})},
                                    "emulation.faults")
        common = {"rate_scale": self.rate_scale, "faults": plan}
        self.devices: dict[str, EmulatedDevice] = {}
        self.ports: dict[str, str] = {}
        self._world = world

        laser = rig.laser
        if laser is not None and (name := emulated_name(laser.transport.get("port"))):
            device = SimulatedLaser(laser, world, laser_rng)
            self._add(name, lambda port: Scip2Emulator(
                port, laser, lambda t: device.measure(*self.motion.pose_at(t)),
                seed=seed, **common, **options.get("laser", {})))

        sonars = [s for s in rig.sonars if emulated_name(s.transport.get("port"))]
        if sonars:
            self._add_sonars(rig, sonars, world, sonar_rngs, seed, common)

        odometry = rig.odometry
        if odometry.source == "odometry" and (
                name := emulated_name(odometry.transport.get("port"))):
            drift = Odometry(self.motion.pose_at(0.0), odometry_rng)
            assert odometry.wheel_base is not None and odometry.ticks_per_metre is not None
            self._add(name, lambda port: OdometryBoardEmulator(
                port, lambda t: drift.update(tuple(self.motion.pose_at(t))),
                wheel_base=odometry.wheel_base, ticks_per_metre=odometry.ticks_per_metre,
                seed=seed, **common))
        if not self.devices:
            raise DflogError(f"rig {rig.name!r}: no transport port is \"{EMULATOR_PORT}<name>\""
                             ": nothing to emulate")

    def _motion(self, options: dict[str, Any], rng: np.random.Generator) -> Motion:
        blueprint = self.blueprint
        start = blueprint.start_pose()
        if options.get("trajectory", "path") == "stations":
            return stop_and_go(start, blueprint.stations, rng)
        waypoints = blueprint.paths[0].waypoints if blueprint.paths else blueprint.stations
        duration = float(options.get("duration_s", TRAJECTORY_HOURS * 3600.0))
        return follow_path(start, waypoints, duration=duration)

    def _add_sonars(self, rig: Rig, sonars: list, world: World, rngs: list,
                    seed: int, common: dict[str, Any]) -> None:
        wiring = sonar_wiring(rig)
        index = {spec.name: i for i, spec in enumerate(rig.sonars)}

        def measure(spec):
            device = SimulatedSonar(spec, world, rngs[index[spec.name]])
            return lambda t: device.measure(*self.motion.pose_at(t))

        if wiring.kind == "mux":
            name = emulated_name(sonars[0].transport["port"])
            by_name = {spec.name: spec for spec in sonars}
            measures = {channel: measure(by_name[sonar])
                        for channel, sonar in wiring.channels.items() if sonar in by_name}
            self._add(name, lambda port: MuxSonarEmulator(port, measures, seed=seed, **common))
            return
        for spec in sonars:
            self._add(emulated_name(spec.transport["port"]),
                      lambda port, spec=spec: DirectSonarEmulator(port, spec.name,
                                                                  measure(spec), seed=seed,
                                                                  **common))

    def _add(self, name: str | None, make) -> None:
        assert name is not None
        if name in self.devices:
            return  # several sensors behind one emulated port (the multiplexer)
        port = PtyPort(self.directory / name)
        self.devices[name] = make(port)
        self.ports[f"{EMULATOR_PORT}{name}"] = str(port.path)

    def start(self) -> dict[str, str]:
        """Start every device; returns transport port -> path to open."""
        # load the compiled ray caster now, not while a device should be streaming
        self._world.cast(0.0, 0.0, np.zeros(1), 1.0)
        for device in self.devices.values():
            device.start()
        return dict(self.ports)

    def pause(self) -> dict[str, dict[str, int]]:
        """Stop streaming everywhere; returns the final counts per device."""
        for device in self.devices.values():
            device.pause()
        return self.stats()

    def stats(self) -> dict[str, dict[str, int]]:
        return {name: dict(device.stats) for name, device in self.devices.items()}

    def stop(self) -> None:
        for device in self.devices.values():
            device.stop()
        if self._own_directory:
            shutil.rmtree(self.directory, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    """The emulators in a process of their own, controlled through stdin/stdout (JSON lines)."""
    parser = argparse.ArgumentParser(prog="python -m recorders.emulators.runner")
    parser.add_argument("rig", type=Path)
    parser.add_argument("--dir", type=Path, default=None)
    parser.add_argument("--rate-scale", type=float, default=None)
    args = parser.parse_args(argv)
    for number in (signal.SIGINT, signal.SIGTERM):  # stop quietly, links removed
        signal.signal(number, lambda *_: sys.exit(0))
    try:
        emulators = EmulatorSet(load_rig(args.rig), args.dir, args.rate_scale)
    except DflogError as error:
        print(json.dumps({"error": str(error), "type": type(error).__name__}), flush=True)
        return 2
    ports = emulators.start()
    print(json.dumps({"ports": ports, "blueprint": emulators.blueprint.to_toml(),
                      "metadata": emulation_metadata(emulators.rig, emulators.blueprint)}),
          flush=True)
    try:
        for line in sys.stdin:
            command = line.strip()
            if command == "pause":
                print(json.dumps({"stats": emulators.pause()}), flush=True)
            elif command == "stop":
                break
    finally:
        emulators.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
