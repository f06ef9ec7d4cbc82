"""Fixtures the test modules share: simulated recordings made once per session, and ports.

Helpers that are plain functions and constants live in ``tests/support/``.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

SimulatedRecording = Callable[..., Path]


@pytest.fixture(scope="session")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> SimulatedRecording:
    """``simulated(environment, seed, duration=S | stations=True)``: the simulator's recording,
    made once per session for each set of arguments (the same arguments give the same bytes).
    Read it, never change it: other tests share the file."""
    from recorders.sim.session import simulate

    folder = tmp_path_factory.mktemp("simulated")
    made: dict[tuple, Path] = {}

    def recording(environment: str, seed: int, *, duration: float | None = None,
                  stations: bool = False) -> Path:
        key = (environment, seed, duration, stations)
        if key not in made:
            mode = "stations" if stations else f"{duration:g}s"
            path = folder / f"{environment}-seed{seed}-{mode}" / f"{environment}.mcap"
            path.parent.mkdir()
            simulate(environment, path, seed=seed, duration=duration, stations=stations)
            made[key] = path
        return made[key]

    return recording


@dataclass
class PortReservation:
    """A loopback port the OS chose, held (bound) until ``release()`` right before its use, so
    that no other process can take it in between (bind-then-release would leave a window)."""

    socket: socket.socket = field(repr=False)
    port: int

    def release(self) -> int:
        """Unbind and return the port, for the server that is about to bind it."""
        self.socket.close()
        return self.port


@pytest.fixture
def free_ports() -> Iterator[Callable[[int], list[PortReservation]]]:
    """``free_ports(n)``: n distinct loopback ports, each held until released (all are released
    when the test ends)."""
    held: list[socket.socket] = []

    def reserve(count: int) -> list[PortReservation]:
        reservations = []
        for _ in range(count):
            probe = socket.socket()
            probe.bind(("127.0.0.1", 0))
            held.append(probe)
            reservations.append(PortReservation(probe, probe.getsockname()[1]))
        return reservations

    yield reserve
    for probe in held:
        probe.close()
