"""Built-in rigs of common research robots: their sonar rings as published, ready by name.

``--rig pioneer-3dx`` (wherever a rig file is taken) reads ``pioneer-3dx.toml`` from this
package, so the rigs travel with an installed dflog. Each file cites where its numbers come from
(ARIA's robot parameter files for the sonar positions and headings). They carry no laser: a bag
imported with one takes its laser's mount from the bag's transforms.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

from dflog.errors import ConfigError


@dataclass(frozen=True)
class BuiltinRig:
    """One built-in rig: its name (``--rig NAME``), the robot and where its geometry is from."""

    name: str
    robot: str
    source: str


BUILTIN_RIGS = (
    BuiltinRig("pioneer-2dx", "Pioneer 2-DX", "ARIA params/p2dx.p (reedhedges/AriaCoda)"),
    BuiltinRig("pioneer-3dx", "Pioneer 3-DX", "ARIA params/p3dx.p (reedhedges/AriaCoda)"),
    BuiltinRig("pioneer-3at", "Pioneer 3-AT", "ARIA params/p3at.p (reedhedges/AriaCoda)"),
    BuiltinRig("peoplebot", "PeopleBot", "ARIA params/peoplebot-sh.p (reedhedges/AriaCoda)"),
)


def builtin_names() -> tuple[str, ...]:
    """The names of the built-in rigs, in the order ``dflog rigs`` lists them."""
    return tuple(rig.name for rig in BUILTIN_RIGS)


def builtin_rig_text(name: str) -> str:
    """The TOML text of the built-in rig ``name``; ConfigError naming the known ones otherwise."""
    if name not in builtin_names():
        raise ConfigError(f"rig {name!r}: no such file, and no built-in rig of that name "
                          f"(built-in: {', '.join(builtin_names())}; `dflog rigs` lists them)")
    return resources.files(__name__).joinpath(f"{name}.toml").read_text(encoding="utf-8")
