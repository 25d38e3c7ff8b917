"""A plain (not editable) install of the working tree, and the way back from an installed file
to the repository file it came from.

The repository's folders are mapped into the one namespace by setuptools' ``package-dir``
(profiles/ -> cfstream.profiles, ...). Tools that read source files (mypy, import-linter)
cannot follow that mapping in the source tree, and an editable install's import hook is
invisible to them, so they read a plain install instead; ``repo_path`` maps what they report
back to the file a developer edits. Run as a script, it installs into the folder it is given.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
import tempfile
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# Not part of a build: copying them would only slow the copy (or, for build/, install stale
# files that setuptools' in-tree build directory keeps after their source was deleted).
_NOT_COPIED_AT_ROOT = frozenset((".git", ".venv", "build", "dist", "out", "report"))
_NOT_COPIED = shutil.ignore_patterns("__pycache__", "*.egg-info", ".*_cache", ".hypothesis")


def _not_copied(folder: str, names: list[str]) -> set[str]:
    ignored = set(_NOT_COPIED(folder, names))
    if Path(folder) == REPO:
        ignored |= _NOT_COPIED_AT_ROOT.intersection(names)
    return ignored


def install(target: Path) -> None:
    """Install the working tree (committed or not) into ``target`` as ``pip install`` would,
    without its dependencies (the running environment has them). The build runs on a copy of
    the tree, so the repository gets no build/ folder whose leftovers a later build would ship.
    """
    with tempfile.TemporaryDirectory(prefix="cfstream-src.") as tmp:
        source = Path(tmp) / "src"
        shutil.copytree(REPO, source, ignore=_not_copied)
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
             "--no-build-isolation", "--no-warn-script-location", "--target", str(target),
             str(source)],
            check=True,
        )


@contextmanager
def installed() -> Iterator[Path]:
    """A temporary folder holding a plain install of the working tree, removed afterwards."""
    with tempfile.TemporaryDirectory(prefix="cfstream-site.") as site:
        install(Path(site))
        yield Path(site)


@functools.cache
def package_dirs() -> list[tuple[str, str]]:
    """(installed folder, repository folder) for each package-dir entry of pyproject.toml,
    as POSIX paths ending in '/', the most specific first (cfstream/profiles/ before
    cfstream/)."""
    with (REPO / "pyproject.toml").open("rb") as f:
        mapping = tomllib.load(f)["tool"]["setuptools"]["package-dir"]
    pairs = [(package.replace(".", "/") + "/", folder.rstrip("/") + "/")
             for package, folder in mapping.items()]
    return sorted(pairs, key=lambda pair: len(pair[0]), reverse=True)


def repo_path(installed: str) -> str:
    """The repository path (relative to its root) of an installed path relative to the install
    folder, e.g. 'cfstream/profiles/onoff.py' -> 'profiles/onoff.py'; other paths unchanged."""
    for installed_dir, repo_dir in package_dirs():
        if installed.startswith(installed_dir):
            return repo_dir + installed[len(installed_dir):]
    return installed


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(f"usage: {sys.argv[0]} TARGET-FOLDER")
    install(Path(sys.argv[1]))
