"""Every file tsc writes goes through here, and every file it reads from a run folder.

- **A write never follows a link.** Its target must be absent or a regular file: a
  symbolic link, a FIFO or a folder there is refused. A file is written whole or not
  at all (a temporary file beside it, renamed into place); an appended record is
  whole or not there (a failed append is cut back off).
- **A read never blocks**: what is not a regular file (a FIFO would wait for a writer
  forever, ``/dev/zero`` never ends) is refused.
- **A folder tsc is about to write a run into** holds no links and no special files
  (:func:`check_folder`), checked before the first write.

Every failure is a :class:`FileError`, whose message is one line: the file, what is
wrong (the disk is full, the folder is read-only, ...) and what to do.
"""

from __future__ import annotations

import errno
import io
import json
import logging
import os
import stat
import sys
import tempfile
from pathlib import Path

WHY = {  # an OSError's errno, said for a person
    errno.ENOSPC: "the disk is full; free some space and run again",
    errno.EDQUOT: "the disk quota is used up; free some space and run again",
    errno.EROFS: "the file system is read-only; choose a folder you can write",
    errno.EACCES: "permission denied; choose a folder you can write",
    errno.EPERM: "permission denied; choose a folder you can write",
    errno.EISDIR: "it is a folder",
    errno.ENOTDIR: "a part of its path is a file, not a folder",
    errno.ENAMETOOLONG: "its name is too long for the file system",
}


class FileError(OSError):
    """A file tsc cannot read or write, said in one line; ``errno`` as the system gave it."""

    def __init__(self, message: str, code: int | None = None):
        super().__init__(message)
        self.errno = code


def kind_of(mode: int) -> str:
    """What a file system entry is, in words."""
    for test, name in ((stat.S_ISLNK, "a symbolic link"), (stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def _not_regular(path, mode: int) -> FileError:
    return FileError(f"{path} is {kind_of(mode)}, not a regular file: tsc reads and writes only regular files there; "
                     "replace it with the file it should be, or remove it")


def _failed(doing: str, path, err: OSError) -> FileError:
    return FileError(f"cannot {doing} {path}: {WHY.get(err.errno, err.strerror or str(err))}", err.errno)


def excerpt(value, limit: int = 60) -> str:
    """A value read from a file, as a message shows it: its ``repr`` (one line, escapes
    visible), cut to ``limit`` characters with the length said."""
    text = repr(value)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text):,} characters)"


def not_a_file(path) -> str | None:
    """Why ``path`` cannot be read as a regular file (for a setting that names one), or None."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        return "no such file" if err.errno == errno.ENOENT else WHY.get(err.errno, err.strerror)
    return None if stat.S_ISREG(mode) else f"it is {kind_of(mode)}, not a regular file"


def _open(path, flags: int, doing: str) -> int:
    """A descriptor of the regular file ``path`` (never blocking on a FIFO)."""
    try:
        fd = os.open(path, flags | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
    except OSError as err:
        if err.errno in (errno.ELOOP, errno.ENXIO, errno.EISDIR):  # O_NOFOLLOW met a link; a FIFO with no reader
            raise _not_regular(path, os.lstat(path).st_mode) from None
        if err.errno == errno.ENOENT:
            raise FileError(f"{path} does not exist", err.errno) from None
        raise _failed(doing, path, err) from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise _not_regular(path, mode)
    return fd


def read_bytes(path) -> bytes:
    """The content of the regular file ``path``."""
    fd = _open(path, os.O_RDONLY, "read")
    try:
        with os.fdopen(fd, "rb") as fh:
            return fh.read()
    except OSError as err:
        raise _failed("read", path, err) from None


def read_text(path) -> str:
    """``path`` as UTF-8 text (a UnicodeDecodeError, a ValueError, if it is not)."""
    return read_bytes(path).decode("utf-8")


def _check_target(path: Path) -> None:
    """A write may replace a regular file, nothing else."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as err:
        raise _failed("write", path, err) from None
    if not stat.S_ISREG(mode):
        raise FileError(f"{path} is {kind_of(mode)}: tsc writes only regular files and never through a link; "
                        "remove it, or write elsewhere")


def make_folder(path, follow: bool = False) -> Path:
    """Make the folder ``path`` (and its parents) if need be; refuse a file there, and
    a link unless ``follow`` (a folder the user names may be a link; one tsc names inside a run folder may not)."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise FileError(f"{path} is a file, not a folder: name a folder", errno.EEXIST) from None
    except OSError as err:
        raise _failed("make the folder", path, err) from None
    mode = (os.stat if follow else os.lstat)(path).st_mode
    if not stat.S_ISDIR(mode):
        raise FileError(f"{path} is {kind_of(mode)}, not a folder: tsc never writes through a link; remove it, or "
                        "write elsewhere")
    return path


def write_atomic(path, content: bytes | str) -> None:
    """Write ``content`` to ``path`` whole or not at all: into a temporary file beside
    it, then renamed over it. The folder is made if need be."""
    path = Path(path)
    data = content.encode("utf-8") if isinstance(content, str) else content
    _check_target(path)
    make_folder(path.parent, follow=True)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        raise _failed("write", path, err) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o644)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        Path(tmp).unlink(missing_ok=True)
        if isinstance(err, OSError):
            raise _failed("write", path, err) from None
        raise


def write_all(contents: dict) -> None:
    """Write several files (path -> content), each as :func:`write_atomic` does, once
    every target is known to be one a write may replace."""
    for path in contents:
        _check_target(Path(path))
    for path, content in contents.items():
        write_atomic(path, content)


def write_json_atomic(path, data: dict) -> None:
    write_atomic(path, json.dumps(data, indent=2))


def write_gif(path, frames: list) -> None:
    """Every other frame, at 25 per second, looping."""
    import imageio.v2 as imageio

    buffer = io.BytesIO()
    imageio.mimsave(buffer, frames[::2], format="GIF", duration=1 / 25, loop=0)
    write_atomic(path, buffer.getvalue())


def append_record(path, record: bytes | str, sync: bool = False) -> None:
    """Append one whole record (a line) to ``path``, made if absent: if the write fails
    (a full disk), what it wrote is cut back off, so no record is ever torn.
    ``sync``: on disk before this returns (a person's answer)."""
    data = record.encode("utf-8") if isinstance(record, str) else record
    fd = _open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, "append to")
    try:
        size = os.fstat(fd).st_size
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(fd, view):]
            if sync:
                os.fsync(fd)
        except OSError as err:
            os.ftruncate(fd, size)
            raise _failed("append to", path, err) from None
    finally:
        os.close(fd)


def truncate(path, size: int) -> None:
    """Cut the regular file ``path`` to ``size`` bytes (never through a link)."""
    fd = _open(path, os.O_WRONLY | os.O_NOFOLLOW, "truncate")
    try:
        os.ftruncate(fd, size)
    finally:
        os.close(fd)


def open_lock(path):
    """The lock file ``path`` (made if absent), open for ``fcntl.flock``."""
    return os.fdopen(_open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, "write"), "a")


def check_folder(folder) -> None:
    """Refuse to write into ``folder`` if anything below it is a link or a special file
    (a FIFO, a socket, a device): a shared run or sweep folder could point tsc's writes
    (Hydra's ``.hydra/``, the log, the lock, the answers, the results) at any file the
    user can write. The folder itself may be a link (you named it)."""
    folder = Path(folder)
    if not folder.exists():
        return
    if not folder.is_dir():
        raise FileError(f"{folder} is a file, not a folder: name a folder for the run", errno.ENOTDIR)
    for root, dirs, files in os.walk(folder):  # links to folders are listed, never followed
        for name in dirs + files:
            path = os.path.join(root, name)
            mode = os.lstat(path).st_mode
            if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
                raise FileError(f"{path} is {kind_of(mode)}: tsc writes into no folder that holds links or special "
                                f"files (a write could land outside it); remove it, or use another folder")


class LogFile(logging.Handler):
    """A log file (Hydra's job log, ``train.log``) written by :func:`append_record`,
    a record at a time: never through a link, never a torn line. If it cannot be
    written (a full disk), that is said once and the log goes on on the console."""

    def __init__(self, filename: str, mode: str = "a", encoding: str | None = None, delay: bool = False):
        super().__init__()
        self.path = Path(filename)
        self.failed = False

    def emit(self, record: logging.LogRecord) -> None:
        if self.failed:
            return
        try:
            append_record(self.path, self.format(record) + "\n")
        except FileError as err:
            self.failed = True
            print(f"[tsc] {err}; the log goes on on the console only", file=sys.stderr)
