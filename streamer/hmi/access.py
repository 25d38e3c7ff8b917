"""Who may move the crane from the page: the HMI's password, and the sessions it opens.

Reading is open to anyone who reaches the page (it listens on loopback by default). Moving
and stopping go to the daemon with the HMI process's own credentials, so the daemon cannot
tell one web user from another: the HMI itself asks for a password first. It is kept as one
scrypt hash (:mod:`cfstream.streamer.passwords`) in a file only the service may read; without
that file the page is read-only for everyone.

A login opens a session: a random token in an HttpOnly, SameSite=Strict cookie, and a second
random token, the CSRF token, that the page sends back in a header with every POST (a page
of another site cannot read it, nor send that header without the browser asking first).
"""

from __future__ import annotations

import os
import secrets
import stat
import time
from dataclasses import dataclass, field

from cfstream.errors import ConfigError
from cfstream.outfile import check_writable, open_output
from cfstream.streamer.passwords import HASH_FORMAT, check_password, hash_password

#: how long a session lasts after its last POST or refresh (s): about a shift
SESSION_S = 8 * 3600.0
#: most sessions open at once; the oldest is dropped beyond that
MAX_SESSIONS = 64
#: the cookie holding the session's token
COOKIE = "cfstream_hmi"


def read_password_file(path: str) -> str:
    """The hash stored in ``path`` (one ``scrypt$...`` line; ``#`` comments allowed).

    Refused (ConfigError naming ``--password-file``) when the file is readable or writable by
    its group or others: the hash is a secret too, open to an offline guessing attack."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError as exc:
        raise ConfigError("--password-file", f"{path}: {exc.strerror or exc}") from None
    with os.fdopen(fd, encoding="utf-8") as stream:
        info = os.fstat(stream.fileno())
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError("--password-file", f"{path} is not a regular file")
        if info.st_mode & 0o077:
            raise ConfigError("--password-file",
                              f"{path} is accessible to its group or others (mode "
                              f"{stat.S_IMODE(info.st_mode):04o}); chmod 600 it")
        try:
            lines = [line.strip() for line in stream.read(4096).splitlines()]
        except UnicodeDecodeError:
            raise ConfigError("--password-file", f"{path} is not UTF-8 text") from None
    hashes = [line for line in lines if line and not line.startswith("#")]
    if len(hashes) != 1 or not HASH_FORMAT.match(hashes[0]):
        raise ConfigError("--password-file", f"{path} must hold one scrypt$... line "
                                             "(`cfstream hmi --set-password FILE` writes it)")
    return hashes[0]


def write_password_file(path: str, password: str) -> None:
    """Write ``password``'s hash to ``path``, created with mode 0600 (replacing any), through
    :func:`cfstream.outfile.open_output` (a FIFO there is refused, never blocks)."""
    if not password:
        raise ConfigError("--set-password", "the password is empty")
    check_writable(path, "--set-password")  # a directory, a socket: refused naming the flag
    text = f"# cfstream hmi password (scrypt)\n{hash_password(password)}\n"
    with open_output(path, "--set-password", mode=0o600) as stream:
        stream.write(text.encode("utf-8"))


@dataclass
class Session:
    """An operator's login: its CSRF token and when it lapses (monotonic s)."""

    csrf: str
    expires: float = field(default_factory=lambda: time.monotonic() + SESSION_S)


class Access:
    """The password (None: nobody may move from the page) and the open sessions."""

    def __init__(self, password_hash: str | None) -> None:
        self.password_hash = password_hash
        self._sessions: dict[str, Session] = {}

    @property
    def enabled(self) -> bool:
        """Whether logging in is possible at all."""
        return self.password_hash is not None

    def login(self, password: str) -> tuple[str, Session] | None:
        """A new session's (token, session) when ``password`` is right, else None. Slow on
        purpose (scrypt): run it off the event loop."""
        if self.password_hash is None or not check_password(password, self.password_hash):
            return None
        if len(self._sessions) >= MAX_SESSIONS:
            del self._sessions[min(self._sessions, key=lambda t: self._sessions[t].expires)]
        token = secrets.token_urlsafe(32)
        session = Session(secrets.token_urlsafe(32))
        self._sessions[token] = session
        return token, session

    def session(self, token: str | None) -> Session | None:
        """The live session of ``token`` (lapsed ones are forgotten), its lease renewed."""
        if token is None:
            return None
        session = self._sessions.get(token)
        now = time.monotonic()
        if session is None or session.expires < now:
            self._sessions.pop(token, None)
            return None
        session.expires = now + SESSION_S
        return session

    def logout(self, token: str | None) -> None:
        if token is not None:
            self._sessions.pop(token, None)
