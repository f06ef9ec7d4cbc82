"""Writing outputs: the one path through which every command writes the files and folders a user
names. An output is checked before the work that ends in writing it starts (so a refusal costs
nothing), written beside its name under a temporary one, and moved into place only when it is
complete, so a failed or interrupted run leaves the output location exactly as it was, an
earlier run's results included. One rule for every command: the output it names may be created,
the folder it goes in must exist already (a mistyped path is refused, not created).

The reading side is ``dflog.world.files``; both stand on the lowest floor so that recorders,
analysis and the commands share them.
"""

from __future__ import annotations

import ctypes
import fcntl
import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path

from dflog.errors import DflogError


def check_output(path: Path, force: bool, what: str = "file") -> None:
    """Refuse an output that cannot or must not be written: a folder where a file is expected
    (or a file where a folder is), a missing parent folder, an existing output without
    ``force``."""
    if what == "file" and path.is_dir():
        raise DflogError(f"{path}: the output is a folder, expected a file name")
    if what == "folder" and path.exists() and not path.is_dir():
        raise DflogError(f"{path}: the output is a file, expected a folder")
    if not path.parent.is_dir():
        state = "is not a folder" if path.parent.exists() else "does not exist"
        raise DflogError(f"{path}: the output's folder {path.parent} {state}")
    if path.exists() and not force and not (what == "folder" and not any(path.iterdir())):
        raise DflogError(f"{path}: the output exists; pass --force to replace it")


def prepare_output_file(path: Path, force: bool) -> None:
    """Check that the file ``path`` can be written (``check_output``, and its folder writable by
    this user), so that work that ends in writing it is refused before it starts."""
    if path.is_dir():
        raise DflogError(f"{path}: a directory, expected a file to write")
    check_output(path, force)
    if not os.access(path.parent, os.W_OK):
        raise DflogError(f"{path}: its folder {path.parent} is not writable")


def make_output_folder(path: Path) -> Path:
    """The output folder ``path``, created if missing (its parent must exist), for a command
    whose results are files inside it that each appear when complete (``results_into``)."""
    check_output(path, force=True, what="folder")
    try:
        path.mkdir(exist_ok=True)
    except OSError as error:
        raise DflogError(f"{path}: cannot create the output folder ({error.strerror})") \
            from None
    return path


@contextmanager
def output_lock(path: Path) -> Iterator[None]:
    """Hold ``path`` for one run: a second run writing the same output is refused while the
    first holds it. The lock is an flock on ``.NAME.lock`` beside ``path`` (released by the
    kernel if the process dies; the file is removed when the run ends)."""
    lock_path = lock_file(path)
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as error:
            raise DflogError(f"{path}: cannot write beside the output ({error.strerror})") \
                from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "another"
            os.close(fd)
            raise DflogError(f"{path}: another dflog run (process {holder}) is writing this "
                             "output; wait for it to finish or choose another name") from None
        try:  # the lock file may have been removed by the run that held it before us
            if os.stat(lock_path).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        with suppress(OSError):
            os.unlink(lock_path)
        os.close(fd)


def lock_file(path: Path) -> Path:
    """The file whose flock holds ``path`` for one run (``output_lock``)."""
    return path.with_name(f".{path.name}.lock")


def partial_name(path: Path, hidden: bool = True) -> Path:
    """A unique name beside ``path``; hidden, globs such as ``*.mcap`` do not match it."""
    return path.with_name(f"{'.' if hidden else ''}{path.name}.{secrets.token_hex(4)}.partial")


@contextmanager
def output_file(path: Path, force: bool, live: bool = False) -> Iterator[Path]:
    """A new, unique temporary file beside ``path`` that is renamed to ``path`` only when the
    block succeeds, so a failed or interrupted run never leaves a half-written file under the
    requested name, nor touches an earlier one. ``path`` is locked meanwhile (``output_lock``).

    An existing ``path`` is replaced only with ``force``. ``live`` (a recording session): the
    temporary file is named visibly, ``NAME.<id>.partial``, and kept when the block fails with
    something in it, since what it holds can be recovered.
    """
    path = Path(path)
    check_output(path, force)
    with output_lock(path):
        check_output(path, force)  # a run that held the lock may have written it meanwhile
        partial = partial_name(path, hidden=not live)
        try:
            os.close(os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
        except OSError as error:
            raise DflogError(f"{path}: cannot write beside the output ({error.strerror})") \
                from None
        try:
            yield partial
            os.replace(partial, path)
        finally:
            if not (live and partial.exists() and partial.stat().st_size):
                partial.unlink(missing_ok=True)


@contextmanager
def output_folder(path: Path, force: bool) -> Iterator[Path]:
    """As ``output_file`` for a folder output: a new temporary folder beside ``path``, swapped
    with ``path`` only when the block succeeds (atomically where Linux's renameat2 allows), so
    an interrupted or failed run leaves an earlier output exactly as it was.

    An existing non-empty ``path`` is replaced only with ``force``; the caller refuses a folder
    that holds anything but its own outputs (they would go with the swap).
    """
    path = Path(path)
    check_output(path, force, "folder")
    with output_lock(path):
        check_output(path, force, "folder")
        partial = partial_name(path)
        try:
            partial.mkdir()
        except OSError as error:
            raise DflogError(f"{path}: cannot write beside the output ({error.strerror})") \
                from None
        try:
            yield partial
            if path.is_dir():
                swap_paths(partial, path)  # partial now holds the earlier output
            else:
                os.replace(partial, path)
        finally:
            shutil.rmtree(partial, ignore_errors=True)


@contextmanager
def results_into(out: Path) -> Iterator[Path]:
    """A new hidden folder inside the existing folder ``out`` to write results into; when the
    block succeeds, each thing written there is moved into ``out`` (a file by one rename; a
    folder such as figures/ swapped with the earlier one, ``swap_paths``), so a failed or
    interrupted block leaves ``out``'s earlier results as they were. What else ``out`` holds
    (a study's simulated recordings) is left alone."""
    staging = out / f".results.{secrets.token_hex(4)}.partial"
    try:
        staging.mkdir()
    except OSError as error:
        raise DflogError(f"{out}: cannot write the results ({error.strerror})") from None
    try:
        yield staging
        for item in sorted(staging.iterdir()):
            target = out / item.name
            if item.is_dir() and target.is_dir():
                swap_paths(item, target)  # the staging folder now holds the earlier one
            else:
                os.replace(item, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def swap_paths(a: Path, b: Path) -> None:
    """Swap two paths in one step (Linux renameat2 RENAME_EXCHANGE); elsewhere, or where the
    filesystem lacks it, two renames with a moment in between where ``b`` is missing."""
    # the symbols already loaded into this process, libc's among them: no library search
    # (ctypes.util.find_library runs ldconfig in a subprocess)
    function = getattr(ctypes.CDLL(None, use_errno=True), "renameat2", None)
    if function is not None and function(_AT_FDCWD, os.fsencode(a), _AT_FDCWD,
                                         os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return
    aside = partial_name(b)
    os.replace(b, aside)
    os.replace(a, b)
    os.replace(aside, a)
