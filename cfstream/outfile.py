"""Writing a file the user named (a cycle log, a CAN log, a figure, a report, identify's
config, the HMI's password file): checked before any work, opened so that it can neither
block nor be left half-written.

What may be written: a regular file (created if missing, replaced if there), or a character
device such as /dev/null (written in place). A FIFO, a socket, a block device or a directory is
refused: opening a FIFO for writing blocks until a reader comes (``run --log fifo`` once hung
after the move, the drives still enabled, deaf to SIGTERM), a block device would be
overwritten.

:func:`check_writable` asks before the work (nothing enabled yet): a refusal is a ConfigError
naming the option, exit code 2. :func:`open_output` opens when the work is done, checked again
on the open file (``fstat``). A character device is opened non-blocking (``O_NONBLOCK``: a
FIFO swapped in meanwhile fails at once instead of blocking). A regular file is written as a
hidden temporary beside it, made new (``O_EXCL``: it opens nothing that was there), and
renamed into place once complete, so that it is never seen half-written (:func:`replacing`,
which the daemon's fsync'd writes share: ``durable.write_atomically``); a temporary
that a kill -9 left behind (``.NAME.cfstream-PID.tmp``, its process gone) is removed by the
next write of NAME. (``O_TMPFILE`` would leave none at all, but linking it needs /proc and a
kernel that allows it, and the sandboxes CI runs in refuse the link with EXDEV.) Symbolic
links are followed (a user's ``--log`` may be one; the file written is its target's): these
are files the user asked for by name, unlike the daemon's own, which
:func:`cfstream.textfile.read_text` reads without following.

A file written while the work runs (the CAN traffic log, which grows for as long as the bus is
open, and which a crash midway should leave holding the frames up to then) is opened by
:func:`open_in_place` instead: in place, non-blocking and checked on the open file as above,
and emptied only once known to be a regular file.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
from collections.abc import Iterator
from typing import BinaryIO

from cfstream.errors import ConfigError
from cfstream.textfile import FILE_KINDS

#: A temporary of NAME is ``.NAME.cfstream-PID.tmp``, beside it: PID tells whether its writer
#: is still there.
_MARK = ".cfstream-"


def check_writable(path: str, option: str) -> None:
    """Refuse (ConfigError naming ``option``) a file that could not be written after the work
    (a move's log, a simulation's figure), without creating it: its directory missing or not
    writable, or the path something else than a regular file or a character device."""
    directory = os.path.dirname(os.path.abspath(path))
    try:
        mode: int | None = os.stat(path).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise ConfigError(option, f"cannot write {path}: {exc.strerror}") from None
    if mode is not None and stat.S_ISDIR(mode):
        raise ConfigError(option, f"{path} is a directory")
    if mode is not None:
        _require_writable_kind(mode, path, option)
    if not os.path.isdir(directory):
        raise ConfigError(option, f"cannot write {path}: no directory {directory}")
    if not (os.access(path, os.W_OK) if mode is not None
            else os.access(directory, os.W_OK | os.X_OK)):
        raise ConfigError(option, f"cannot write {path}")


@contextlib.contextmanager
def open_output(path: str, option: str, *, mode: int | None = None,
                sync: bool = False) -> Iterator[BinaryIO]:
    """``path`` open for writing (binary), put in place when the block ends without an error
    (module docstring); a new file gets exactly ``mode`` (None: 0666 less the umask), and is
    fsync'd before the rename with ``sync``. ConfigError naming ``option`` when it is no longer
    a file that may be written; OSError when writing fails (a full disk): the caller words
    it."""
    target = os.path.realpath(path)
    if _is_character_device(target):
        with _opened(target, path, option, 0) as stream:
            yield stream
        return
    directory, name = os.path.split(target)
    _remove_strays(directory, name)
    temporary = os.path.join(directory, f".{name}{_MARK}{os.getpid()}.tmp")
    with replacing(target, temporary, mode, sync=sync) as fd, \
            _checked(os.fdopen(fd, "wb", closefd=False), path, option) as stream:
        yield stream


def open_in_place(path: str, option: str, *, new: bool = False) -> BinaryIO:
    """``path`` open for writing (binary) from its start, in place: for a file written while
    the work runs (module docstring), which the caller closes. Made if missing (with ``new``,
    made new: ``O_EXCL``, FileExistsError if anything is there, which it leaves as it was).
    ConfigError naming ``option`` when it is not a file that may be written (a FIFO or a
    socket swapped in after :func:`check_writable` fails at once, never blocks), checked on
    the open file before a regular file is emptied (a device is written as it is); OSError
    when it cannot be opened: the caller words it."""
    # no O_TRUNC: emptied once it is known to be a regular file
    stream = _opened(path, path, option, os.O_CREAT | (os.O_EXCL if new else 0))
    try:
        if stat.S_ISREG(os.fstat(stream.fileno()).st_mode):
            os.ftruncate(stream.fileno(), 0)
    except OSError:
        stream.close()
        raise
    return stream


@contextlib.contextmanager
def replacing(target: str, temporary: str, mode: int | None = None, *,
              sync: bool = False) -> Iterator[int]:
    """The one write-a-temporary-then-rename of cfstream, shared by the user's files
    (:func:`open_output`) and the daemon's state (``durable.write_atomically``, which also
    makes the directory entry durable): ``temporary``, beside ``target``, made new (whatever
    a crash left under its name removed first: a FIFO there would block, a link lead
    elsewhere), with exactly ``mode`` (None: 0666 less the umask), as a file descriptor; when
    the block ends without an error, fsync'd if ``sync``, closed and renamed onto ``target``
    (a rename opens nothing: whatever is there, no block). On any error it is removed and
    ``target`` left as it was."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(temporary)
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC,
                 0o666 if mode is None else mode)
    try:
        try:
            if mode is not None:
                os.fchmod(fd, mode)  # exactly ``mode``, whatever the umask or an older file
            yield fd
            if sync:
                os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(OSError):  # a full disk must not keep half a file
            os.unlink(temporary)
        raise


def _remove_strays(directory: str, name: str) -> None:
    """Remove the temporaries of ``name`` that a writer killed midway left (its process is
    gone): each write of a file clears what an earlier one could not."""
    prefix = f".{name}{_MARK}"
    with contextlib.suppress(OSError), os.scandir(directory) as entries:
        for entry in entries:
            pid = entry.name[len(prefix):-len(".tmp")]
            if (entry.name.startswith(prefix) and entry.name.endswith(".tmp")
                    and pid.isdigit() and not _alive(int(pid))):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _is_character_device(path: str) -> bool:
    try:
        return stat.S_ISCHR(os.stat(path).st_mode)
    except FileNotFoundError:
        return False


def _opened(target: str, path: str, option: str, flags: int) -> BinaryIO:
    """``target`` (the file at ``path``, the stream's name) open for writing (binary, with
    ``flags``), :func:`_checked`. Opened with ``O_NONBLOCK``, so that a FIFO there never
    blocks: without a reader it fails at once, as a socket or a directory does (ConfigError
    naming ``option``); with one, it is opened, and refused once open."""
    def nonblocking(name: str, _flags: int) -> int:  # (open's own flags would truncate)
        try:
            return os.open(name, os.O_WRONLY | os.O_NONBLOCK | os.O_CLOEXEC | flags, 0o666)
        except OSError as exc:
            if exc.errno in (errno.ENXIO, errno.EISDIR):  # a FIFO without a reader, a socket
                with contextlib.suppress(OSError):  # (gone again meanwhile: the OSError)
                    _require_writable_kind(os.stat(name).st_mode, path, option)
            raise
    return _checked(open(target, "wb", opener=nonblocking), path, option)


def _checked(stream: BinaryIO, path: str, option: str) -> BinaryIO:
    """``stream``, refused (closed) unless a regular file or a character device once open
    (``fstat``), then set back to blocking writes: on a regular file ``O_NONBLOCK`` changes
    nothing, but on a character device (a terminal, a serial line) a full buffer would fail
    a write with EAGAIN, half-written, where a blocking one waits (/dev/null never does; a
    full one, /dev/full, reports ENOSPC either way)."""
    try:
        _require_writable_kind(os.fstat(stream.fileno()).st_mode, path, option)
    except ConfigError:
        stream.close()
        raise
    os.set_blocking(stream.fileno(), True)
    return stream


def _require_writable_kind(mode: int, path: str, option: str) -> None:
    if not (stat.S_ISREG(mode) or stat.S_ISCHR(mode)):
        kind = FILE_KINDS.get(stat.S_IFMT(mode), "a special file")
        raise ConfigError(option, f"{path} is {kind}, not a regular file")
