"""Disk faults for the daemon's tests and benches: ENOSPC injected into its writes, a small
tmpfs to fill for real, an observer of every move it starts, a small compaction threshold.

The patches are Python run in the daemon's process before its CLI starts
(``DaemonProcess(patch=...)``); join several with :func:`patches`. Holds no tests itself.

- :func:`enospc_patch`: while a flag file exists, every ``os.write`` to a file under the state
  directory (or the part of it the flag names) writes half of what it is given and, once a
  single byte is left, fails with ENOSPC: each record or file being written is torn, as on a
  disk that fills mid-write. No mount is needed, so this runs everywhere.
- :func:`tmpfs`: a tmpfs of a given size mounted for the test (root only; None where mount is
  not permitted, with the reason); :func:`fill` leaves ``slack`` bytes free on it.
- :func:`observer_patch`: every move the daemon hands to its runner is appended, by job name,
  to a log outside the state directory before it starts: the moves as they happened, not as
  the daemon's own journal tells them.
- :func:`self_kill_patch`: the daemon SIGKILLs itself at random points of its own work.
- :data:`STUCK_FILING`: filing a job named "stuck" is refused (EACCES).
"""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

#: filing any job whose spool file says "stuck" fails, as for a file the daemon may not move
#: (EACCES: not the disk's fault, so not retried until the next start)
STUCK_FILING = '''
import cfstream.streamer.daemon.spool
_finish = cfstream.streamer.daemon.spool.Spool.finish
def _stuck(self, path, **options):
    if "stuck" in path:
        raise PermissionError(13, "Permission denied", path)
    return _finish(self, path, **options)
cfstream.streamer.daemon.spool.Spool.finish = _stuck
'''


def patches(*parts: str) -> str:
    """Several patches run one after the other."""
    return "\n".join(parts)


def enospc_patch(flag: Path, state_dir: Path) -> str:
    """ENOSPC (after a torn partial write) for the state directory's files while ``flag``
    exists; only for those under ``state_dir/<text>`` when the flag holds a text
    (``journal.jsonl``, ``done/``)."""
    return f'''
import errno as _errno, os as _os
_write = _os.write
_FLAG, _UNDER = {str(flag)!r}, {str(state_dir.resolve()) + os.sep!r}
def _full_disk_write(fd, data):
    try:
        with open(_FLAG) as flag:
            under = _UNDER + flag.read().strip()
    except FileNotFoundError:
        under = None
    if under is not None:
        try:
            target = _os.readlink(f"/proc/self/fd/{{fd}}")
        except OSError:
            target = ""
        head, name = _os.path.split(target)
        if _os.path.join(head, name.lstrip(".")).startswith(under):  # or its hidden temporary
            if len(data) <= 1:
                raise OSError(_errno.ENOSPC, "No space left on device (injected)")
            return _write(fd, memoryview(data)[:len(data) // 2])
    return _write(fd, data)
_os.write = _full_disk_write
'''


def observer_patch(log: Path) -> str:
    """Every job handed to the runner appended to ``log`` (its name, one line) first."""
    return f'''
import os as _os
import cfstream.streamer.loop.sequence as _runner  # the run_job the daemon calls
_run_job = _runner.run_job
def _observed_run_job(job, *args, **options):
    fd = _os.open({str(log)!r}, _os.O_WRONLY | _os.O_APPEND | _os.O_CREAT, 0o600)
    try:
        _os.write(fd, (job.name + "\\n").encode())
    finally:
        _os.close(fd)
    return _run_job(job, *args, **options)
_runner.run_job = _observed_run_job
'''


def small_compaction_patch(limit: int) -> str:
    """The daemon compacts its journal once past ``limit`` bytes (instead of 8 MiB)."""
    return f'''
import cfstream.streamer.daemon.supervisor as _supervisor
_supervisor.COMPACT_BYTES = {int(limit)}
'''


def observed_moves(log: Path) -> list[str]:
    """The job names the observer saw start, in order."""
    return log.read_text().split() if log.exists() else []


@contextlib.contextmanager
def tmpfs(path: Path, size: int) -> Iterator[str | None]:
    """A tmpfs of ``size`` bytes mounted on ``path`` for the context; yields None when it
    is mounted, else why it could not be (not root, no CAP_SYS_ADMIN, no mount(8))."""
    path.mkdir(parents=True, exist_ok=True)
    try:
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755",
                                  "tmpfs", str(path)], capture_output=True, text=True)
    except OSError as exc:
        yield f"mount(8) cannot be run: {exc}"
        return
    if mounted.returncode != 0:
        yield f"mount -t tmpfs is not permitted here: {mounted.stderr.strip()}"
        return
    try:
        yield None
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def fill(directory: Path, slack: int) -> Path:
    """Fill the filesystem of ``directory`` with a ballast file leaving about ``slack``
    bytes free; the ballast's path (remove it to free the space again)."""
    ballast = directory / "ballast"
    fd = os.open(ballast, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        chunk = b"\0" * 65536
        while True:
            try:
                os.write(fd, chunk)
            except OSError as exc:
                if exc.errno != errno.ENOSPC:
                    raise
                if len(chunk) == 1:
                    break
                chunk = chunk[:len(chunk) // 2]
        os.ftruncate(fd, max(0, os.fstat(fd).st_size - slack))
    finally:
        os.close(fd)
    return ballast


def self_kill_patch(state_dir: Path, probability: float, seed: int) -> str:
    """The daemon SIGKILLs itself at random points of its own work: before or after any
    write, rename, link or unlink in the state directory (each with ``probability``), and at
    a tick of a move (a twentieth of that), drawn from ``seed``. A kill -9 at a random point,
    without the race of one sent from outside."""
    return f'''
import os as _os, random as _random, signal as _signal
import cfstream.streamer.loop.sequence as _runner  # the run_job the daemon calls
_draw = _random.Random({int(seed)})
_P, _IN = {float(probability)!r}, {str(state_dir.resolve()) + os.sep!r}
def _maybe_die(p=_P):
    if _draw.random() < p:
        _os.kill(_os.getpid(), _signal.SIGKILL)
def _in_state(path):
    try:
        return _os.path.realpath(_os.fsdecode(path)).startswith(_IN)
    except (TypeError, ValueError):
        return False
def _fd_in_state(fd):
    try:
        return _os.readlink(f"/proc/self/fd/{{fd}}").startswith(_IN)
    except OSError:
        return False
def _killing(call, inside):
    def wrapped(*args, **options):
        hit = inside(args[0])
        if hit:
            _maybe_die()
        result = call(*args, **options)
        if hit:
            _maybe_die()
        return result
    return wrapped
_os.write = _killing(_os.write, _fd_in_state)
for _name in ("rename", "replace", "link", "unlink"):
    setattr(_os, _name, _killing(getattr(_os, _name), _in_state))
_run_job_killing = _runner.run_job
def _run_job_killed_mid_move(job, *args, on_cycle=None, **options):
    def tick():
        _maybe_die(_P / 20)
        if on_cycle is not None:
            on_cycle()
    return _run_job_killing(job, *args, on_cycle=tick, **options)
_runner.run_job = _run_job_killed_mid_move
'''
