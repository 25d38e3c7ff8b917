"""Validating parsed config and job files key by key (reading them: :mod:`cfstream.yamlfile`).

Every error names the dotted key path at fault (``axes.trolley.limits.v_max: must be > 0``) and
the file it came from. A :class:`Section` records which keys were read; ``done()`` rejects the
rest, so a typo is an error rather than a silently ignored option (Klipper's ``check_unused``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from cfstream.errors import ConfigError
from cfstream.profiles.validate import finite_real, shown
from cfstream.yamlfile import join

#: Largest magnitude of a whole-number key (the C int the OS calls and Python's containers take).
MAX_WHOLE = 2**31 - 1

_REQUIRED = object()


class Section:
    """One mapping of a config or job file under validation.

    Parameters
    ----------
    value : Any
        The parsed YAML value expected to be a mapping with string keys.
    path : str
        Its dotted key path ("" for the top level).
    source : str
        The file (or other origin) it came from, quoted in every error.
    """

    def __init__(self, value: Any, path: str, source: str) -> None:
        self.path, self.source = path, source
        if value is None:
            value = {}
        if not isinstance(value, Mapping):
            raise self._error(path, f"must be a mapping, got {_kind(value)}")
        for name in value:
            if not isinstance(name, str):
                raise self._error(join(path, str(name)), "keys must be text")
        self._items: dict[str, Any] = dict(value)
        self._used: set[str] = set()

    def _error(self, key: str, message: str) -> ConfigError:
        return ConfigError(key or self.source, f"{message} ({self.source})" if key else message)

    def error(self, name: str, message: str) -> ConfigError:
        """A ConfigError naming the key ``name`` of this section."""
        return self._error(join(self.path, name), message)

    def has(self, name: str) -> bool:
        return name in self._items

    def names(self) -> list[str]:
        """The keys present, in file order (for mappings keyed by user names, like axes)."""
        return list(self._items)

    def raw(self, name: str, default: Any = _REQUIRED) -> Any:
        """The value of ``name`` unchecked (marks it read); ``default`` when absent."""
        self._used.add(name)
        if name in self._items:
            return self._items[name]
        if default is _REQUIRED:
            raise self.error(name, "is required")
        return default

    def number(self, name: str, default: Any = _REQUIRED, *, above: float | None = None,
               at_least: float | None = None, at_most: float | None = None,
               nonzero: bool = False) -> float:
        """A finite real number with optional bounds."""
        value = self.raw(name, default)
        if value is default and name not in self._items:
            return value
        return check_number(value, join(self.path, name), self.source, above=above,
                            at_least=at_least, at_most=at_most, nonzero=nonzero)

    def integer(self, name: str, default: Any = _REQUIRED, *, at_least: int = -MAX_WHOLE,
                at_most: int = MAX_WHOLE) -> int:
        """A whole number within bounds (by default +-MAX_WHOLE: a count of ticks, a CPU, a
        priority; a larger one would overflow a C integer wherever it is used)."""
        value = self.raw(name, default)
        if value is default and name not in self._items:
            return value
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, f"must be a whole number, got {_kind(value)}")
        if value < at_least:
            raise self.error(name, f"must be >= {at_least}, got {_kind(value)}")
        if value > at_most:
            raise self.error(name, f"must be <= {at_most}, got {_kind(value)}")
        return value

    def flag(self, name: str, default: bool) -> bool:
        """A YAML boolean (true/false)."""
        value = self.raw(name, default)
        if not isinstance(value, bool):
            raise self.error(name, f"must be true or false, got {_kind(value)}")
        return value

    def text(self, name: str, default: Any = _REQUIRED,
             choices: Sequence[str] | None = None) -> str:
        """A string, optionally one of ``choices``."""
        value = self.raw(name, default)
        if value is default and name not in self._items:
            return value
        if not isinstance(value, str) or not value:
            raise self.error(name, f"must be non-empty text, got {_kind(value)}")
        if choices is not None and value not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def section(self, name: str, required: bool = False) -> Section:
        """The nested mapping ``name`` (empty when absent and not required)."""
        return Section(self.raw(name, _REQUIRED if required else None), join(self.path, name),
                       self.source)

    def items_list(self, name: str) -> list[Any]:
        """The YAML sequence ``name`` (required, non-empty)."""
        value = self.raw(name)
        if not isinstance(value, list) or not value:
            raise self.error(name, f"must be a non-empty list, got {_kind(value)}")
        return value

    def only(self, *names: str) -> None:
        """Reject, before reading anything, a key not among ``names`` (a typo is reported as
        itself, not as the missing key it was meant to be)."""
        for name in self._items:
            if name not in names:
                raise self.error(name, f"unknown key (known here: {', '.join(sorted(names))})")

    def done(self) -> None:
        """Reject every key that was never read: unknown keys are errors."""
        unknown = [name for name in self._items if name not in self._used]
        if unknown:
            known = ", ".join(sorted(self._used)) or "none"
            raise self.error(unknown[0], f"unknown key (known here: {known})")


def check_number(value: Any, key: str, source: str, *, above: float | None = None,
                 at_least: float | None = None, at_most: float | None = None,
                 nonzero: bool = False) -> float:
    """``value`` as a float if it is a finite number inside the bounds, else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(key, f"must be a number, got {_kind(value)} ({source})")
    number = finite_real(value)  # None also for an integer beyond the float range
    if number is None:
        problem = "must be finite"
    elif above is not None and not number > above:
        problem = f"must be > {above:g}"
    elif at_least is not None and number < at_least:
        problem = f"must be >= {at_least:g}"
    elif at_most is not None and number > at_most:
        problem = f"must be <= {at_most:g}"
    elif nonzero and number == 0.0:
        problem = "must not be zero"
    else:
        return number
    raise ConfigError(key, f"{problem}, got {_kind(value)} ({source})")


def _kind(value: Any) -> str:
    """A short description of a parsed YAML value for error messages."""
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return f"boolean {value}"
    if isinstance(value, str):
        return f"text {value[:40]!r}"
    if isinstance(value, dict | list):
        kind = {dict: "a mapping", list: "a list"}[type(value)]
        return kind if value else kind.replace("a ", "an empty ", 1)
    return shown(value)
