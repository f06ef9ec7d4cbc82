"""Serving an .rrd to a browser: the Rerun web viewer and its gRPC proxy, on chosen ports.

The ``rerun`` executable of rerun-sdk serves both (the SDK's own servers cannot choose the bind
address). Everything binds to 127.0.0.1 unless told otherwise; a busy port is refused before
anything starts, naming the port.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO
from urllib.parse import quote, urlparse

from dflog.errors import DflogError

DEFAULT_BIND = "127.0.0.1"
DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876
START_TIMEOUT_S = 30.0
STOP_TIMEOUT_S = 10.0
_ANY_ADDRESS = {"0.0.0.0", "::", ""}


def rerun_executable() -> str:
    """The ``rerun`` command beside this Python (the venv's), else the one on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.exists():
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise DflogError("no 'rerun' executable: expected rerun-sdk's command beside "
                         f"{sys.executable} or on PATH")
    return found


def check_port_free(bind: str, port: int, what: str) -> None:
    """DflogError naming the port when something already listens there (or it cannot be had)."""
    if not 0 < port < 65536:
        raise DflogError(f"{what} port {port}: expected 1..65535")
    family = socket.AF_INET6 if ":" in bind else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        # As servers do: a port whose last connection is still in TIME_WAIT is free.
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((bind, port))
        except OSError as error:
            raise DflogError(f"{what} port {port} on {bind or 'all addresses'} is busy or not "
                             f"available ({error.strerror}): expected a free port") from error


def proxy_url(bind: str, grpc_port: int) -> str:
    """The gRPC proxy's address, as the SDK connects to it and the web page reads from it."""
    host = "127.0.0.1" if bind in _ANY_ADDRESS else bind
    host = f"[{host}]" if ":" in host else host
    return f"rerun+http://{host}:{grpc_port}/proxy"


def viewer_url(bind: str, web_port: int, grpc_port: int) -> str:
    """The page to open: the web viewer, told where its gRPC proxy is."""
    host = "127.0.0.1" if bind in _ANY_ADDRESS else bind
    host = f"[{host}]" if ":" in host else host
    return f"http://{host}:{web_port}/?url={quote(proxy_url(bind, grpc_port), safe='')}"


@dataclass
class WebViewer:
    """A running web viewer serving one .rrd; ``stop()`` ends it."""

    process: subprocess.Popen[bytes]
    url: str
    log: IO[bytes]
    proxy: str = ""  # where an SDK streams to it (``proxy_url``)

    def stop(self) -> None:
        """End the viewer and what it started (the ``rerun`` script runs the real binary as
        its child: both are in the session the viewer was started in), and wait until they are
        gone, so that their ports are free when this returns."""
        group = self.process.pid
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(group, sig)
            except ProcessLookupError:
                break
            deadline = time.monotonic() + STOP_TIMEOUT_S
            while time.monotonic() < deadline and _group_alive(group, self.process):
                time.sleep(0.05)
            if not _group_alive(group, self.process):
                break
        self.log.close()

    def wait(self) -> int:
        return self.process.wait()


def _group_alive(group: int, leader: subprocess.Popen[bytes]) -> bool:
    """Whether any process of the group still runs (the leader is reaped on the way)."""
    leader.poll()
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    return True


def no_display() -> bool:
    """Whether a native viewer has no display to open on (Linux without X11 or Wayland)."""
    return sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                     or os.environ.get("WAYLAND_DISPLAY"))


def unreachable(url: str) -> str | None:
    """None when a Rerun viewer (or gRPC server) answers at ``url``, else why not, in words
    that follow "--connect URL: "."""
    parsed = urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname:
        return (f"expected a Rerun gRPC address such as rerun+http://127.0.0.1:"
                f"{DEFAULT_GRPC_PORT}/proxy")
    port = parsed.port or DEFAULT_GRPC_PORT
    if not listening(parsed.hostname, port):
        return f"no Rerun viewer answers at {parsed.hostname}:{port}"
    return None


def listening(host: str, port: int) -> bool:
    """Whether something accepts TCP connections at host:port."""
    try:
        with socket.create_connection((host, port), timeout=0.5):
            return True
    except OSError:
        return False


def start_web_viewer(rrd: str | os.PathLike[str] | None, bind: str = DEFAULT_BIND,
                     web_port: int = DEFAULT_WEB_PORT,
                     grpc_port: int = DEFAULT_GRPC_PORT) -> WebViewer:
    """Serve ``rrd``, or with None whatever an SDK streams to the gRPC port (``proxy_url``,
    the live view): returns once both ports answer (DflogError if the server does not start
    within START_TIMEOUT_S)."""
    if web_port == grpc_port:
        raise DflogError(f"web viewer port and gRPC port are both {web_port}: expected two "
                         "different ports")
    check_port_free(bind, web_port, "web viewer")
    check_port_free(bind, grpc_port, "gRPC")
    command = [rerun_executable(), "--web-viewer", "--bind", bind, "--port", str(grpc_port),
               "--web-viewer-port", str(web_port), *([] if rrd is None else [str(rrd)])]
    # The viewer opens $BROWSER on start: "true" keeps it from launching one on a server.
    env = {**os.environ, "BROWSER": "true"}
    # The viewer's messages, shown if it fails to start; closed by WebViewer.stop().
    log = tempfile.TemporaryFile()  # noqa: SIM115
    process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=log, stderr=log,
                               env=env, start_new_session=True)
    host = "127.0.0.1" if bind in _ANY_ADDRESS else bind
    deadline = time.monotonic() + START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            log.seek(0)
            last = log.read().decode(errors="replace").strip().splitlines()[-1:]
            log.close()
            raise DflogError(f"the Rerun web viewer exited with status {process.returncode}: "
                             f"{last[0] if last else 'no message'}")
        if listening(host, web_port) and listening(host, grpc_port):
            return WebViewer(process, viewer_url(bind, web_port, grpc_port), log,
                             proxy_url(bind, grpc_port))
        time.sleep(0.2)
    WebViewer(process, "", log).stop()
    raise DflogError(f"the Rerun web viewer did not answer on ports {web_port} and {grpc_port} "
                     f"within {START_TIMEOUT_S:.0f} s")
