"""Ctrl-C and SIGTERM: one line, exit 130 / 143, no traceback, and nothing lost: a recording
finished with its footer (emulators or not), an earlier build as it was, no half-written file.

The commands run as real processes in a session of their own; a signal sent to the session is
what the terminal's Ctrl-C does (it reaches every process of the foreground group)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from dflog.app import cli
from dflog.recording.reader import open_recording
from recorders.session import EMULATED_RIG

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "recordings" / "env1" / "env1.mcap"
MCAP_MAGIC = b"\x89MCAP0\r\n"
PATIENCE_S = 300  # only how long a hung command may take to be noticed, not a speed bound


def python_code(code: str, folder: Path) -> subprocess.CompletedProcess:
    """``code`` run by a fresh Python in ``folder`` (the interpreter's own start, hooks and
    handlers as a new process has them)."""
    return subprocess.run([sys.executable, "-c", code], cwd=folder, capture_output=True,
                          text=True, timeout=PATIENCE_S)


def while_importing(module: str, action: str) -> str:
    """Code that runs ``action`` (a statement) when ``module`` is first asked for, from an
    import finder put first on ``sys.meta_path``: a signal at an exact point of a load."""
    return ("import os, signal, sys\n"
            "class At:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            f"        if name == {module!r}:\n"
            f"            {action}\n"
            "sys.meta_path.insert(0, At())\n")


def run_until(argv: list[str], ready: Callable[[], bool], number: int,
              ) -> subprocess.CompletedProcess:
    """Run ``dflog argv``, send ``number`` to its session once ``ready()``, and wait for it.

    The session is stopped (SIGSTOP) while ``ready()`` is checked again, so the signal reaches
    the command in the state ``ready()`` saw, however late this process got to look."""
    process = subprocess.Popen([sys.executable, "-m", "dflog.app.cli", *argv], cwd=REPO,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    deadline = time.monotonic() + PATIENCE_S
    try:
        while not _stopped_when(ready, process):
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "the command never got ready"
            time.sleep(0.01)
        os.killpg(process.pid, number)  # pending until the session runs on
        os.killpg(process.pid, signal.SIGCONT)
        out, err = process.communicate(timeout=PATIENCE_S)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    return subprocess.CompletedProcess(argv, process.returncode, out, err)


def _stopped_when(ready: Callable[[], bool], process: subprocess.Popen) -> bool:
    """Whether ``ready()`` holds; if it does, the session is left stopped in that state."""
    if not ready():
        return False
    os.killpg(process.pid, signal.SIGSTOP)
    if ready():
        return True
    os.killpg(process.pid, signal.SIGCONT)
    return False


def _growing_mcap(path: Path) -> bool:
    """Whether ``path`` is an MCAP file being written: some snapshots in (the kernels have
    loaded), not yet ended by the closing magic."""
    try:
        with path.open("rb") as file:
            size = file.seek(0, os.SEEK_END)
            file.seek(max(size - len(MCAP_MAGIC), 0))
            return size > 100_000 and file.read() != MCAP_MAGIC
    except FileNotFoundError:
        return False


def partials(folder: Path) -> list[Path]:
    return [p for p in folder.iterdir() if p.name.endswith(".partial")]


@pytest.mark.parametrize(("number", "status", "reason"), [
    (signal.SIGINT, 130, "stopped by Ctrl-C"), (signal.SIGTERM, 143, "stopped by SIGTERM")])
def test_record_with_emulators_stops_with_a_finished_file(number, status, reason, tmp_path):
    out = tmp_path / "session.mcap"

    def recording() -> bool:  # scans have reached the file (its size grows past the header)
        return any(p.stat().st_size > 50_000 for p in partials(tmp_path))

    done = run_until(["record", "--rig", str(EMULATED_RIG), "--out", str(out)], recording,
                     number)
    assert done.returncode == status, done.stderr
    assert "Traceback" not in done.stderr and "KeyboardInterrupt" not in done.stderr
    assert done.stdout.splitlines()[0].endswith(f"s): {reason}")
    rec = open_recording(out)  # a footer and an index: no recover needed
    assert rec.channels["/scan"].message_count > 0
    events = rec.events()["msg"].to_list()
    assert any(text.startswith("session stopped") and reason in text for text in events)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["session.mcap"]


@pytest.mark.parametrize(("number", "status", "line"), [
    (signal.SIGINT, 130, "dflog build: interrupted"),
    (signal.SIGTERM, 143, "dflog build: stopped by SIGTERM")])
def test_an_interrupted_rebuild_leaves_the_earlier_build_as_it_was(number, status, line,
                                                                   tmp_path):
    out = tmp_path / "maps"
    assert cli.main(["build", str(SHIPPED), "--out", str(out), "--snapshot", "end"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def building() -> bool:  # the new build's grids.mcap has snapshots but no footer yet
        # (after the swap the temporary folder holds the earlier build, which is complete)
        return any(_growing_mcap(p / "grids.mcap") for p in partials(tmp_path))

    done = run_until(["build", str(SHIPPED), "--out", str(out), "--snapshot", "reading",
                      "--force"], building, number)
    assert (done.returncode, done.stderr.strip()) == (status, line)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps"]


def test_an_interrupted_view_leaves_no_rrd(tmp_path):
    out = tmp_path / "view.rrd"
    done = run_until(["view", str(SHIPPED), "--out", str(out), "--snapshot", "reading"],
                     lambda: any(p.stat().st_size for p in partials(tmp_path)), signal.SIGINT)
    assert (done.returncode, done.stderr.strip().splitlines()[-1]) == (
        130, "dflog view: interrupted")
    assert "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("raised", "status", "line"), [
    (KeyboardInterrupt, 130, "dflog info: interrupted"),
    (cli.Terminated, 143, "dflog info: stopped by SIGTERM")])
def test_a_signal_while_a_command_starts_up_is_one_line(raised, status, line, monkeypatch,
                                                        capsys):
    def loading(name: str) -> None:  # a command module is being imported
        raise raised

    monkeypatch.setattr(cli.importlib, "import_module", loading)
    assert cli.main(["info", str(SHIPPED)]) == status
    assert capsys.readouterr().err == line + "\n"


def test_a_ctrl_c_while_the_command_line_module_loads_is_one_line_and_130(tmp_path):
    code = (while_importing("dflog.errors", "raise KeyboardInterrupt")
            + "import dflog.app.cli\n")
    done = python_code(code, tmp_path)
    assert (done.returncode, done.stderr) == (130, "dflog: interrupted\n")


def test_a_sigterm_while_the_command_line_module_loads_is_one_line_and_143(tmp_path):
    code = (while_importing("argparse", "os.kill(os.getpid(), signal.SIGTERM)")
            + "import dflog.app.cli\n"
            "print('went on')\n")
    done = python_code(code, tmp_path)
    assert (done.returncode, done.stdout, done.stderr) == (143, "", "dflog: stopped by SIGTERM\n")


def test_loading_the_command_line_module_leaves_the_sigterm_handler_as_it_was(tmp_path):
    code = ("import signal\n"
            "before = signal.getsignal(signal.SIGTERM)\n"
            "import dflog.app.cli\n"
            "print(signal.getsignal(signal.SIGTERM) is before)\n")
    done = python_code(code, tmp_path)
    assert (done.returncode, done.stdout) == (0, "True\n")


def test_sigterm_is_raised_as_terminated_while_a_command_runs(monkeypatch, capsys):
    def run(args: object) -> int:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # the handler raises Terminated at once
        return 0

    import dflog.app.commands.info as info

    monkeypatch.setattr(info, "run", run)
    previous = signal.getsignal(signal.SIGTERM)
    assert cli.main(["info", str(SHIPPED)]) == 143
    assert capsys.readouterr().err == "dflog info: stopped by SIGTERM\n"
    assert signal.getsignal(signal.SIGTERM) == previous


def test_a_signal_while_a_kernel_loads_waits_until_it_has_loaded():
    from analysis.kernels import _SignalsDeferredOnLoad

    steps: list[str] = []

    def loading() -> int:  # a Ctrl-C lands while numba loads: here, inside the first call
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(20):  # Python code, where an unblocked signal is raised at once
            time.sleep(0.001)
        steps.append("loaded")
        return 7

    kernel = _SignalsDeferredOnLoad(loading)
    with pytest.raises(KeyboardInterrupt):
        kernel()
    assert steps == ["loaded"]  # the load ran to its end, then the interrupt was raised
    with pytest.raises(KeyboardInterrupt):  # loaded: later calls are not guarded
        kernel()
    assert steps == ["loaded"]


def test_a_signal_while_signals_are_deferred_reaches_its_handler_after_the_block():
    from dflog.signals import signals_deferred

    handled: list[tuple[int, list[str]]] = []
    steps: list[str] = []
    previous = {number: signal.signal(number, lambda number, _frame: handled.append(
        (number, list(steps)))) for number in (signal.SIGINT, signal.SIGTERM)}
    try:
        handlers = {number: signal.getsignal(number) for number in previous}
        with pytest.raises(ValueError), signals_deferred():  # the block fails: still handed over
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(20):  # Python code, where a signal's handler runs at once
                time.sleep(0.001)
            steps.append("ran to its end")
            raise ValueError
        assert handled == [(signal.SIGTERM, ["ran to its end"])]
        assert {number: signal.getsignal(number) for number in previous} == handlers
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def test_handlers_are_all_set_even_when_pending_signals_raise_on_the_way(monkeypatch):
    """``signal.signal`` first runs pending signals' handlers; two that raise, one after the
    other, still leave every handler set, and the first exception is raised."""
    import dflog.signals

    pending = [KeyboardInterrupt("first"), KeyboardInterrupt("second")]
    installed: dict[int, object] = {}

    def signal_with_pending(number: int, handler: object) -> None:
        if pending:
            raise pending.pop(0)
        installed[number] = handler

    monkeypatch.setattr(dflog.signals.signal, "signal", signal_with_pending)
    with pytest.raises(KeyboardInterrupt, match="first"):
        dflog.signals._install({signal.SIGINT: "a", signal.SIGTERM: "b"})
    assert installed == {signal.SIGINT: "a", signal.SIGTERM: "b"}


def test_a_signal_while_a_fragile_package_loads_waits_until_it_has_loaded(
        tmp_path, monkeypatch, capsys):
    from dflog.app import interrupts

    (tmp_path / "fragile_ext.py").write_text(
        "import os, signal, time\n"
        "os.kill(os.getpid(), signal.SIGINT)  # a Ctrl-C while the package initialises\n"
        "for _ in range(20):\n"
        "    time.sleep(0.001)  # Python code, where a raised interrupt would land\n"
        f"open({str(tmp_path / 'loaded')!r}, 'w').close()\n")
    (tmp_path / "importing_command.py").write_text(
        "def configure(parser):\n"
        "    pass\n"
        "def run(args):\n"
        "    import fragile_ext\n"
        "    return 0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(interrupts, "FRAGILE_IMPORTS", frozenset({"fragile_ext"}))
    monkeypatch.setitem(cli.COMMANDS, "importing", ("importing_command", "a test command"))
    assert cli.main(["importing"]) == 130
    assert capsys.readouterr().err == "dflog importing: interrupted\n"
    assert (tmp_path / "loaded").exists()  # the package ran to its end, then it was raised
    assert "fragile_ext" not in sys.modules
    assert not any(isinstance(f, interrupts.DeferredImports) for f in sys.meta_path)


def test_an_interrupt_dropped_on_the_way_stops_the_command_at_its_next_step(
        tmp_path, monkeypatch, capsys):
    from dflog.app import interrupts

    (tmp_path / "lossy_command.py").write_text(
        "import os, signal, time\n"
        "from dflog.app import interrupts\n"
        "def configure(parser):\n"
        "    pass\n"
        "def run(args):\n"
        "    try:\n"
        "        os.kill(os.getpid(), signal.SIGINT)\n"
        "        for _ in range(100):\n"
        "            time.sleep(0.001)\n"
        "    except KeyboardInterrupt:\n"
        "        pass  # dropped, as C code may drop it\n"
        "    interrupts.raise_noted()  # the command's next progress step\n"
        "    return 0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setitem(cli.COMMANDS, "lossy", ("lossy_command", "a test command"))
    assert cli.main(["lossy"]) == 130
    assert capsys.readouterr().err == "dflog lossy: interrupted\n"
    interrupts.raise_noted()  # forgotten once the command has ended


def run_entry(tmp_path: Path, run_body: str) -> subprocess.CompletedProcess:
    """``dflog probe`` as its own process run by ``python -m`` like ``python -m dflog.app.cli``
    (Python's exit status handling differs from ``-c``), ``probe`` being a command whose
    ``run(args)`` is ``run_body``."""
    (tmp_path / "probe_command.py").write_text(
        "import atexit, os, signal, time\n"
        "def configure(parser):\n"
        "    pass\n"
        "def run(args):\n" + "".join(f"    {line}\n" for line in run_body.splitlines()))
    (tmp_path / "probe_main.py").write_text(
        "from dflog.app import cli\n"
        "cli.COMMANDS['probe'] = ('probe_command', 'a test command')\n"
        "cli.sys.argv[1:] = ['probe']\n"
        "cli.entry()\n")
    return subprocess.run([sys.executable, "-m", "probe_main"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=PATIENCE_S)


def test_a_ctrl_c_inside_code_run_from_a_string_still_exits_130(tmp_path):
    # dataclasses, namedtuple and numba run generated code through exec/eval: a bare
    # KeyboardInterrupt leaving such code made Python end the process by SIGINT at exit
    done = run_entry(tmp_path, "exec('os.kill(os.getpid(), signal.SIGINT)\\n'\n"
                               "     'for _ in range(100):\\n'\n"
                               "     '    time.sleep(0.001)\\n')\n"
                               "return 0")
    assert (done.returncode, done.stderr) == (130, "dflog probe: interrupted\n")


def test_a_signal_after_the_command_has_ended_changes_nothing(tmp_path):
    # as if Ctrl-C came while Python tears down, after the command's last line
    done = run_entry(tmp_path, "def late():\n"
                               "    os.kill(os.getpid(), signal.SIGINT)\n"
                               "    os.kill(os.getpid(), signal.SIGTERM)\n"
                               "    for _ in range(100):\n"
                               "        time.sleep(0.001)\n"
                               "atexit.register(late)\n"
                               "print('done')\n"
                               "return 0")
    assert (done.returncode, done.stdout, done.stderr) == (0, "done\n", "")


@pytest.mark.parametrize(("command", "output"), [
    ("build", "maps"), ("view", "view.rrd"), ("metrics", "m.csv")])
def test_a_noted_interrupt_stops_a_command_at_its_first_step(command, output, tmp_path,
                                                             monkeypatch, capsys):
    from dflog.app import interrupts

    monkeypatch.setattr(interrupts, "_noted", [signal.SIGTERM])  # raised, then dropped
    assert cli.main([command, str(SHIPPED), "--out", str(tmp_path / output)]) == 143
    assert capsys.readouterr().err.strip().splitlines()[-1] == \
        f"dflog {command}: stopped by SIGTERM"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("recordings", ["files", "rooms"])
def test_a_noted_interrupt_stops_a_study_at_its_first_step(recordings, tmp_path, monkeypatch,
                                                           capsys):
    from dflog.app import interrupts

    spec = tmp_path / "spec.toml"
    spec.write_text('[[configuration]]\nname = "df"\n[recordings]\n'
                    + (f'files = ["{SHIPPED}"]\n' if recordings == "files"
                       else 'rooms = ["env1"]\nseeds = [2]\n'))  # seed 2 is simulated first
    out = tmp_path / "study"
    monkeypatch.setattr(interrupts, "_noted", [signal.SIGTERM])  # raised, then dropped
    assert cli.main(["study", str(spec), "--out", str(out), "--workers", "1"]) == 143
    assert capsys.readouterr().err.strip().splitlines()[-1] == "dflog study: stopped by SIGTERM"
    assert [p.relative_to(out) for p in out.rglob("*") if p.is_file()] == []


def test_a_failed_load_of_the_command_line_module_takes_its_hooks_out(tmp_path):
    code = ("import signal, sys\n"
            "sys.modules['dflog.app.interrupts'] = None  # the module fails to load\n"
            "try:\n"
            "    import dflog.app.cli\n"
            "except ImportError:\n"
            "    pass\n"
            "print(sys.excepthook is sys.__excepthook__,\n"
            "      signal.getsignal(signal.SIGTERM) == signal.SIG_DFL)\n")
    done = python_code(code, tmp_path)
    assert (done.returncode, done.stdout) == (0, "True True\n")


def test_loading_the_command_line_module_again_leaves_a_commands_handlers_alone(tmp_path):
    code = ("import signal, sys\n"
            "def mine(signum, frame): pass\n"
            "hook = lambda *args: None\n"
            "signal.signal(signal.SIGTERM, mine)\n"
            "sys.excepthook = hook\n"
            "seen = []\n"
            + while_importing("argparse", "seen.append((signal.getsignal(signal.SIGTERM) is "
                                          "mine, sys.excepthook is hook))")
            + "import dflog.app.cli\n"
            "print(seen, signal.getsignal(signal.SIGTERM) is mine, sys.excepthook is hook)\n")
    done = python_code(code, tmp_path)
    assert (done.returncode, done.stdout) == (0, "[(True, True)] True True\n")
