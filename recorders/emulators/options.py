"""Which of a rig's ports are emulated, and its ``[emulation]`` table checked: a light module,
so that the recorder refuses a bad option before any emulator child starts (the child loads the
simulator, which takes seconds).

Keys (see :mod:`recorders.emulators.runner` for what they do): ``environment``, ``trajectory``
("path" or "stations"), ``seed`` (an integer), ``rate_scale`` and ``duration_s`` (positive),
``[emulation.laser]`` (``start_mode``, ``clock_start_ms``, ``clock_drift_ppm``) and
``[emulation.faults]`` (FaultPlan keys).
"""

from __future__ import annotations

import math
from typing import Any

from dflog.errors import ConfigError
from dflog.world.environments import check_environment
from dflog.world.rig import Rig
from recorders.emulators.device import FaultPlan
from recorders.emulators.scip2 import START_MODES

EMULATION_KEYS = {"environment", "trajectory", "seed", "rate_scale", "duration_s", "laser",
                  "faults"}
LASER_KEYS = {"start_mode", "clock_start_ms", "clock_drift_ppm"}
TRAJECTORIES = ("path", "stations")
EMULATOR_PORT = "emulator:"  # a rig transport port "emulator:<device>" is emulated


def emulated_name(port: Any) -> str | None:
    """``"laser"`` for a transport port ``"emulator:laser"``, None for a real port."""
    if isinstance(port, str) and port.startswith(EMULATOR_PORT):
        return port[len(EMULATOR_PORT):]
    return None


def uses_emulators(rig: Rig) -> bool:
    """Whether any of the rig's transports names an emulated port."""
    transports = [*(s.transport for s in rig.sonars), rig.odometry.transport,
                  *([rig.laser.transport] if rig.laser else [])]
    return any(emulated_name(t.get("port")) for t in transports)


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, int | float)


def emulation_options(rig: Rig, source: str | None = None) -> dict[str, Any]:
    """The rig's [emulation] table, every key and value checked (ConfigError names the key,
    and the rig file ``source`` when given)."""
    where = f"{source}: emulation" if source else f"rig {rig.name!r}: emulation"
    options = dict(rig.emulation)
    unknown = sorted(set(options) - EMULATION_KEYS)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key "
                          f"(known: {', '.join(sorted(EMULATION_KEYS))})")
    for key, meaning in (("rate_scale", "a positive factor (10 = ten times the real rates)"),
                         ("duration_s", "a positive number of seconds")):
        value = options.get(key, 1.0)
        if not (_is_number(value) and 0 < value < math.inf):
            raise ConfigError(f"{where}.{key}: expected {meaning}, got {value!r}")
    seed = options.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"{where}.seed: expected an integer, got {seed!r}")
    trajectory = options.get("trajectory", "path")
    if trajectory not in TRAJECTORIES:
        raise ConfigError(f"{where}.trajectory: expected \"path\" or \"stations\", "
                          f"got {trajectory!r}")
    environment = options.get("environment", "env1")
    if not isinstance(environment, str):
        raise ConfigError(f"{where}.environment: expected a shipped environment, random:SEED "
                          f"or a blueprint path, got {environment!r}")
    check_environment(environment)
    _check_laser(options.get("laser", {}), f"{where}.laser")
    faults = options.get("faults", {})
    if not isinstance(faults, dict):
        raise ConfigError(f"{where}.faults: expected a table, got {faults!r}")
    FaultPlan.from_table(faults, f"{where}.faults")
    return options


def _check_laser(laser: Any, where: str) -> None:
    if not isinstance(laser, dict):
        raise ConfigError(f"{where}: expected a table, got {laser!r}")
    unknown = sorted(set(laser) - LASER_KEYS)
    if unknown:
        raise ConfigError(f"{where}.{unknown[0]}: unknown key "
                          f"(known: {', '.join(sorted(LASER_KEYS))})")
    if laser.get("start_mode", "scip2") not in START_MODES:
        raise ConfigError(f"{where}.start_mode: expected one of {', '.join(START_MODES)}, "
                          f"got {laser['start_mode']!r}")
    clock = laser.get("clock_start_ms", 0)
    if isinstance(clock, bool) or not isinstance(clock, int) or clock < 0:
        raise ConfigError(f"{where}.clock_start_ms: expected a whole number >= 0, got {clock!r}")
    drift = laser.get("clock_drift_ppm", 0.0)
    if not (_is_number(drift) and math.isfinite(drift)):
        raise ConfigError(f"{where}.clock_drift_ppm: expected a number, got {drift!r}")
