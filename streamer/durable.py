"""Writes that survive a power loss: fsync'd files and directory entries. (Whether a file given
on the command line can be written once the work is done is :mod:`cfstream.outfile`'s
question.)"""

from __future__ import annotations

import os

from cfstream.outfile import replacing


def write_all(fd: int, data: bytes) -> None:
    """``os.write`` until every byte of ``data`` is written."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def fsync_directory(path: str) -> None:
    """Make the directory's entries (a create, a rename) durable."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def probe_space(directory: str, size: int) -> None:
    """Write ``size`` bytes into a hidden file in ``directory``, fsync and remove it: an
    OSError (a full disk, a quota, a read-only or failing filesystem) says that writing
    there does not work now."""
    path = os.path.join(directory, ".space-probe")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
    try:
        write_all(fd, bytes(size))
        os.fsync(fd)
    finally:
        os.close(fd)
        os.unlink(path)


def write_atomically(path: str, data: bytes, mode: int = 0o640) -> None:
    """Replace ``path`` by ``data`` all at once: write a hidden temporary (``.NAME.tmp``),
    fsync, rename, fsync the directory (:func:`cfstream.outfile.replacing`). The file is new
    (its owner the writer, its mode ``mode``); a failed write leaves no temporary behind."""
    directory, name = os.path.split(path)
    with replacing(path, os.path.join(directory, f".{name}.tmp"), mode, sync=True) as fd:
        write_all(fd, data)
    fsync_directory(directory)
