"""The ``dflog`` command line.

Each sub-command lives in its own module exposing ``configure(parser)`` (add the arguments)
and ``run(args) -> int``. Modules are imported only when their command runs, so ``dflog --help``
and quick commands stay fast and a heavy dependency of one command never slows another.

Ctrl-C and SIGTERM stop any command, from start-up on, with one line on stderr and exit status
130 or 143 (128 + the signal), no traceback; commands that must finish a file on either signal
(``record``) handle them themselves while they run.
"""

from __future__ import annotations

import os
import sys


def _quiet_interrupt(kind: type[BaseException], value: BaseException, traceback: object) -> None:
    """A Ctrl-C that arrives while this module is still loading (before ``main`` can catch it)
    ends with one line and exit status 130 (Python would end the process by SIGINT)."""
    if issubclass(kind, KeyboardInterrupt):
        print("dflog: interrupted", file=sys.stderr, flush=True)
        os._exit(130)  # nothing has started yet that needs ending
    else:
        sys.__excepthook__(kind, value, traceback)  # type: ignore[arg-type]


def _quiet_sigterm(signum: int, frame: object) -> None:
    """A SIGTERM that arrives while this module is still loading: one line and exit status 143
    (Python would end the process by the signal, silently)."""
    print("dflog: stopped by SIGTERM", file=sys.stderr, flush=True)
    os._exit(143)  # nothing has started yet that needs ending


import signal  # noqa: E402
import threading  # noqa: E402

# The load-time hooks go in only where nobody has set their own (not while a command runs and
# imports this module again, e.g. under ``python -m``), and are taken out once it has loaded.
_hook_interrupts = sys.excepthook is sys.__excepthook__
_hook_sigterm = (threading.current_thread() is threading.main_thread()
                 and signal.getsignal(signal.SIGTERM) == signal.SIG_DFL)
if _hook_interrupts:
    sys.excepthook = _quiet_interrupt
if _hook_sigterm:
    signal.signal(signal.SIGTERM, _quiet_sigterm)


def _unhook() -> None:
    if _hook_interrupts:
        sys.excepthook = sys.__excepthook__
    if _hook_sigterm:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


try:
    # after the hooks, which cover their loading time
    import argparse
    import importlib
    from typing import Any

    from dflog.app import interrupts
    from dflog.app.interrupts import Terminated
    from dflog.errors import ConfigError, DeviceError, DflogError, RecordingError
except BaseException as error:
    if not isinstance(error, KeyboardInterrupt):  # a Ctrl-C still ends with its one line
        _unhook()
    raise

# name -> (module, one-line summary). The summary is here, not in the module, so the top-level
# help needs no imports.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("dflog.app.commands.demo", "run the whole pipeline on the shipped sample data"),
    "info": ("dflog.app.commands.info", "a recording's channels, rates, gaps, rig, problems"),
    "recover": ("dflog.app.commands.recover", "turn a cut or crashed recording into a valid file"),
    "cut": ("dflog.app.commands.cut", "a recording's messages in a time window, on chosen topics"),
    "simulate": ("dflog.app.commands.simulate", "simulate the rig in a shipped environment"),
    "record": ("dflog.app.commands.record", "record a field session from the real sensors"),
    "emulate": ("dflog.app.commands.emulate", "run device emulators on pseudo-terminals"),
    "import": ("dflog.app.commands.importer", "convert CARMEN logs, ROS bags or text tables"),
    "rigs": ("dflog.app.commands.rigs", "the built-in rigs (Pioneer, PeopleBot) for --rig NAME"),
    "build": ("dflog.app.commands.build", "rebuild LGMs, conventional, DF and fused maps"),
    "view": ("dflog.app.commands.view", "scrub through the mapping in Rerun"),
    "metrics": ("dflog.app.commands.metrics", "Table 1 and blueprint metrics over many recordings"),
    "study": ("dflog.app.commands.study", "a declared experiment: paired statistics, figures"),
    "figure": ("dflog.app.commands.figure", "the map panel of one recording as a PNG"),
    "score": ("dflog.app.commands.score", "score any map (map_server, build) against a blueprint"),
    "compare": ("dflog.app.commands.compare", "two maps cell by cell: IoU, agreement, figure"),
    "tune": ("dflog.app.commands.tune", "search dedicated-filter presets against blueprints"),
    "bench": ("dflog.app.commands.bench", "speed and memory benchmarks against named baselines"),
}


# what each exit status means (the error types are dflog.errors')
_EXIT_STATUS = (
    (0, "done"),
    (1, "done, but some inputs had problems (dflog metrics lists them)"),
    (DflogError.exit_code, "bad input (DflogError), or a wrong command line"),
    (ConfigError.exit_code, "a rig, blueprint, preset, option or [emulation] fault (ConfigError)"),
    (RecordingError.exit_code, "a missing, broken or unsuitable recording (RecordingError)"),
    (DeviceError.exit_code, "a serial port or device fault (DeviceError)"),
    (130, "interrupted"),
)


def _top_level_help() -> str:
    width = max(len(name) for name in COMMANDS)
    lines = [
        "usage: dflog COMMAND [options]",
        "",
        "Record, rebuild, view and measure sonar + laser occupancy-grid maps.",
        "",
        "commands:",
    ]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in COMMANDS.items()]
    lines += ["", "Run 'dflog COMMAND --help' for a command's options.",
              "Start with 'dflog demo'.", "", "exit status:"]
    lines += [f"  {code:<4} {meaning}" for code, meaning in _EXIT_STATUS]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    prog = f"dflog {argv[0]}" if argv else "dflog"
    previous = ({number: signal.signal(number, interrupts.stop)
                 for number in (signal.SIGINT, signal.SIGTERM)}
                if threading.current_thread() is threading.main_thread() else {})
    deferred_imports = interrupts.DeferredImports()
    sys.meta_path.insert(0, deferred_imports)
    try:
        return _main(argv)
    except Terminated:
        print(f"{prog}: stopped by SIGTERM", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT
    finally:
        interrupts.forget()
        sys.meta_path.remove(deferred_imports)
        for number, handler in previous.items():
            signal.signal(number, handler)


def _main(argv: list[str]) -> int:
    if not argv or argv[0] in {"-h", "--help", "help"}:
        print(_top_level_help())
        return 0
    if argv[0] == "--version":
        from dflog import __version__

        print(f"dflog {__version__}")
        return 0
    name = argv[0]
    if name not in COMMANDS:
        print(_top_level_help(), file=sys.stderr)
        print(f"\ndflog: error: unknown command {name!r}", file=sys.stderr)
        return 2
    module_name, summary = COMMANDS[name]
    module = importlib.import_module(module_name)
    parser = argparse.ArgumentParser(prog=f"dflog {name}", description=module.__doc__ or summary,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    module.configure(parser)
    args = parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except DflogError as error:
        print(f"dflog {name}: error: {error}", file=sys.stderr)
        return error.exit_code


class _ClosedPipeQuiet:
    """The process's stdout: once the reader of its pipe has gone (``dflog info REC | head -1``),
    the rest of what is printed goes to /dev/null, so the command still finishes its work (a
    result printed before it is written is not lost) and exits with its own status, without a
    BrokenPipeError. Everything else is the stream's own."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            _stdout_to_devnull()
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            _stdout_to_devnull()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _stdout_to_devnull() -> None:
    """Point the stdout descriptor at /dev/null: what is still buffered or printed is dropped,
    and Python's own flush at exit cannot fail on the closed pipe any more."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.__stdout__.fileno())  # type: ignore[union-attr]
    os.close(devnull)


def entry() -> None:
    """The process's entry (the ``dflog`` script, ``python -m dflog.app.cli``): ``main``, then
    exit with its status. ``main`` handles SIGINT and SIGTERM while it runs; after it, one that
    comes while Python tears down (numba, polars' pool: a second or so) ends the process at
    once with the command's own status: no traceback after the command's line, and no hang.
    A closed stdout ends the command quietly with its status; a write that reaches the pipe
    some other way than ``sys.stdout`` ends it with 141 (128 + SIGPIPE, as the shell says)."""
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, signal.SIG_IGN)  # until main sets its handlers
    if sys.stdout is not None and sys.stdout is sys.__stdout__:
        sys.stdout = _ClosedPipeQuiet(sys.stdout)
    try:
        status = main()
        sys.stdout.flush()
    except BrokenPipeError:
        _stdout_to_devnull()
        status = 128 + signal.SIGPIPE
    sys.stderr.flush()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda _number, _frame: os._exit(status))
    sys.exit(status)


_unhook()  # loaded: from here on main (or entry) has the signals

if __name__ == "__main__":
    entry()
