"""The emulators of a rig in a child process, seen from the recorder (a light import: the child
loads the simulator, the recorder does not).

The child (``python -m recorders.emulators.runner RIG``) prints one JSON line with the device
paths, the blueprint of the emulated world and session metadata; it answers ``pause`` with the
counts of what each device sent and exits on ``stop`` or at the end of its input.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dflog.errors import ConfigError, DeviceError, DflogError, RecordingError
from dflog.world.rig import load_rig
from recorders.emulators.options import emulation_options

# the child names its error's type; the parent raises the same type
_ERRORS = {error.__name__: error for error in (ConfigError, DeviceError, RecordingError)}


@dataclass(frozen=True)
class BlueprintText:
    """A blueprint as the TOML text the child sent (all a recording attachment needs)."""

    text: str

    def to_toml(self) -> str:
        return self.text


class EmulatorProcess:
    """Starts the child and talks to it."""

    def __init__(self, rig_path: Path, directory: Path | None = None,
                 rate_scale: float | None = None) -> None:
        # refuse a bad [emulation] table here, at once, not seconds later from the child
        emulation_options(load_rig(rig_path), str(rig_path))
        command = [sys.executable, "-m", "recorders.emulators.runner", str(rig_path)]
        if directory is not None:
            command += ["--dir", str(directory)]
        if rate_scale is not None:
            command += ["--rate-scale", str(rate_scale)]
        # A process group of its own: Ctrl-C at the terminal reaches the recorder only, which
        # stops the child through its stdin (the child also ends when that closes).
        self._process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         text=True, process_group=0)
        answer = self._answer()
        if "error" in answer:
            self._process.wait()
            raise _ERRORS.get(answer.get("type"), DflogError)(answer["error"])
        self.ports: dict[str, str] = answer["ports"]
        self.blueprint = BlueprintText(answer["blueprint"])
        self.metadata: dict[str, str] = answer["metadata"]

    @property
    def pid(self) -> int:
        return self._process.pid

    def _answer(self) -> dict[str, Any]:
        assert self._process.stdout is not None
        line = self._process.stdout.readline()
        if not line:
            self._process.wait()
            raise DflogError(f"the emulators stopped (exit status {self._process.returncode})")
        return json.loads(line)

    def pause(self) -> dict[str, dict[str, int]]:
        """Stop streaming; returns the final counts per device."""
        assert self._process.stdin is not None
        self._process.stdin.write("pause\n")
        self._process.stdin.flush()
        return self._answer()["stats"]

    def stop(self) -> None:
        if self._process.poll() is None:
            with contextlib.suppress(BrokenPipeError):
                assert self._process.stdin is not None
                self._process.stdin.write("stop\n")
                self._process.stdin.close()
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
