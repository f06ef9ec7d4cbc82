"""Reading input files: only regular files are read, so a FIFO, a device or a folder given by
mistake is refused by name at once instead of blocking a command forever. And where the files
shipped inside dflog's packages are."""

from __future__ import annotations

import os
import stat
from importlib.resources import files
from pathlib import Path

from dflog.errors import ConfigError, DflogError

_KINDS = ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def check_regular(path: Path, what: str, error: type[DflogError] = ConfigError) -> None:
    """Refuse ``path`` (a ``what``: "rig file", "recording", ...) with ``error`` unless it is
    an existing regular file (a symbolic link to one will do)."""
    try:
        mode = os.stat(path).st_mode
    except OSError as failure:
        raise error(f"{path}: cannot read {what} ({failure.strerror})") from None
    _check_mode(path, mode, what, error)


def check_not_special(path: Path, what: str, error: type[DflogError] = ConfigError) -> None:
    """Refuse ``path`` with ``error`` when it exists and is neither a regular file nor a folder
    (a FIFO, a device, a socket): an input that may name a file, a folder or a glob."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return  # nothing there (a glob, a missing file): the caller says what it names
    if not stat.S_ISDIR(mode):
        _check_mode(path, mode, what, error)


def read_bytes(path: Path, what: str, error: type[DflogError] = ConfigError) -> bytes:
    """The bytes of the regular file ``path``; opened without blocking, so a FIFO that appears
    between a check and the read is refused too."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as failure:
        raise error(f"{path}: cannot read {what} ({failure.strerror})") from None
    try:
        # before fdopen, which refuses a folder with IsADirectoryError of its own
        _check_mode(path, os.fstat(fd).st_mode, what, error)
    except BaseException:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as file:
        try:
            return file.read()
        except OSError as failure:
            raise error(f"{path}: cannot read {what} ({failure.strerror})") from None


def read_text(path: Path, what: str, error: type[DflogError] = ConfigError) -> str:
    """The UTF-8 text of the regular file ``path`` (a ``what``: "rig file", "blueprint", ...);
    ``error`` names the file when it cannot be read or is not UTF-8."""
    data = read_bytes(path, what, error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as failure:
        raise error(f"{path}: {what} is not UTF-8 text (byte {failure.start}); expected a "
                    "text file") from None


def package_path(package: str, name: str) -> Path:
    """The path of ``name``, a data file or folder shipped inside ``package`` (its rigs, presets,
    blueprints), found through importlib.resources, so an installed wheel and a checkout are read
    alike. Installers unpack a wheel, so the resource is on disk and the readers here, which take
    paths, can check it like any input; ``ConfigError`` if it is not (a zipped package)."""
    resource = files(package).joinpath(name)
    if not isinstance(resource, Path):
        raise ConfigError(f"{resource}: package data of {package} is not a file on disk; "
                          "expected dflog installed unpacked (pip or uv)")
    return resource


def _check_mode(path: Path, mode: int, what: str, error: type[DflogError]) -> None:
    if stat.S_ISREG(mode):
        return
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise error(f"{path}: {kind}, expected a {what} (a regular file)")
