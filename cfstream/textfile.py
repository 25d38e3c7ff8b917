"""Reading a config or job file's text: a regular file only, size-limited, UTF-8.

Apart from the YAML parser (:mod:`cfstream.schema`) so that a reader with no use for it
(``cfstream submit`` hands the text to the daemon, which validates it) does not load it.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from cfstream.errors import ConfigError

#: Largest config or job file accepted (bytes). A job is a few lines; a config a few dozen.
MAX_FILE_BYTES = 64 * 1024


def read_text(path: str | Path, what: str, *, follow_symlinks: bool = True,
              limit: int = MAX_FILE_BYTES) -> str:
    """The text of a config or job file, at most ``limit`` bytes (MAX_FILE_BYTES; a recorded
    CSV is allowed more), UTF-8.

    Anything but a regular file is refused before it is opened: reading a FIFO blocks until a
    writer comes, and opening a device can act on it. The file is then opened non-blocking and
    checked again, so one swapped in meanwhile cannot block the reader either. With
    ``follow_symlinks=False`` a symbolic link is refused too, also one swapped in between the
    check and the open (O_NOFOLLOW): the daemon reads its spool so.
    """
    flags = os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | (0 if follow_symlinks else os.O_NOFOLLOW)
    try:
        _require_regular(os.stat(path, follow_symlinks=follow_symlinks).st_mode, path, what)
        with open(os.open(path, flags), "rb") as stream:
            _require_regular(os.fstat(stream.fileno()).st_mode, path, what)
            data = stream.read(limit + 1)
    except OSError as exc:
        if exc.errno == errno.ELOOP and not follow_symlinks:  # O_NOFOLLOW met a link
            raise ConfigError(str(path), f"{what} is a symbolic link, not a regular file"
                              ) from None
        raise ConfigError(str(path), f"cannot read the {what}: {exc.strerror or exc}") from None
    if len(data) > limit:
        raise ConfigError(str(path), f"{what} is larger than {limit} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), f"{what} is not UTF-8 text (byte {exc.start})") from None


FILE_KINDS = {stat.S_IFIFO: "a FIFO", stat.S_IFDIR: "a directory", stat.S_IFSOCK: "a socket",
               stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device",
               stat.S_IFLNK: "a symbolic link"}


def _require_regular(mode: int, path: str | Path, what: str) -> None:
    if not stat.S_ISREG(mode):
        kind = FILE_KINDS.get(stat.S_IFMT(mode), "a special file")
        raise ConfigError(str(path), f"{what} is {kind}, not a regular file")
