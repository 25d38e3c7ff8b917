"""Reading YAML config and job files safely, and validating them key by key.

Every error names the dotted key path at fault (``axes.trolley.limits.v_max: must be > 0``) and
the file it came from. Only regular files are read (a FIFO would block the reader forever),
size-limited (:mod:`cfstream.textfile`), and parsed with PyYAML's safe loader only, made
stricter (see :class:`StrictLoader`): a key given twice is an error, and plain scalars are
typed by the YAML 1.2 core schema, so ``1:30``, ``0x2``, ``1_0`` or ``yes`` stay text. The
parsed tree is size-limited too (anchors and aliases could otherwise expand a small file into
a huge tree). A :class:`Section` records which keys were read; ``done()`` rejects the rest, so
a typo is an error rather than a silently ignored option (Klipper's ``check_unused``).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from cfstream.errors import ConfigError
from cfstream.profiles.validate import finite_real, shown

# Reading needs no YAML: it lives apart so that ``cfstream submit`` reads a job without loading
# the parser (the daemon validates it); re-exported for the readers of config and jobs.
from cfstream.textfile import MAX_FILE_BYTES as MAX_FILE_BYTES
from cfstream.textfile import read_text as read_text

#: Largest parsed tree accepted (scalars + containers, aliases counted at every use).
MAX_NODES = 20_000
#: Longest integer accepted by the parser (digits). Far beyond any float (309 digits), so the
#: key's own check still names a too-large number; below Python's int-conversion limit (4300).
MAX_INT_DIGITS = 1000
#: Largest magnitude of a whole-number key (the C int the OS calls and Python's containers take).
MAX_WHOLE = 2**31 - 1

_REQUIRED = object()


def join(path: str, key: str | int) -> str:
    """The key path of ``key`` inside ``path``: ``a.b`` for names, ``a[0]`` for indices."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


class StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader, stricter where a silent guess could move steel the wrong way.

    - A key given twice in one mapping is an error: plain YAML keeps the last one, so
      ``distance: 4`` followed by a forgotten ``distance: 400`` would move 400 m. Keys merged
      in with ``<<: *anchor`` may still be overridden, which is what a merge is for.
    - Plain scalars are typed by the YAML 1.2 core schema (:data:`CORE_FORMS`), not PyYAML's
      YAML 1.1 rules: integers are decimal only, floats the decimal and exponent forms
      (``1e-3`` too) and ``.inf``/``.nan``, booleans only true/false, null as ``~``/``null``
      or nothing. Everything else is text: ``1:30`` (YAML 1.1: 90), ``0x2``, ``0b11``,
      ``0o7``, ``1_0`` (YAML 1.1: 10), ``yes``/``on`` (YAML 1.1: true) or a date reach the
      key's own check as text, which refuses them by name; ``010`` is 10 (YAML 1.1: 8). A
      scalar tagged ``!!int``, ``!!float`` or ``!!bool`` must have the same form. Merge keys
      (``<<``, not in YAML 1.2) stay.
    """

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            first_line: dict[Any, int] = {}
            for key_node, _ in node.value:
                if not isinstance(key_node, yaml.ScalarNode) or key_node.tag == _MERGE_TAG:
                    continue
                key = self.construct_object(key_node)
                if key in first_line:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {key!r} (first given at line "
                        f"{first_line[key]})", key_node.start_mark)
                first_line[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)

    def construct_core_scalar(self, node: yaml.ScalarNode) -> Any:
        """An int, float or bool scalar, refused unless in its YAML 1.2 core form."""
        value = self.construct_scalar(node)
        if not CORE_FORMS[node.tag].fullmatch(value):
            raise yaml.constructor.ConstructorError(
                None, None, f"{value!r} is not a YAML 1.2 {node.tag.rsplit(':', 1)[-1]}",
                node.start_mark)
        if node.tag == _INT_TAG:
            return _decimal(value, node)
        return value.lower() == "true" if node.tag == _BOOL_TAG else self.construct_yaml_float(node)


def _decimal(value: str, node: yaml.ScalarNode) -> int:
    """A core-form integer, decimal even with leading zeros (YAML 1.1 read ``010`` as 8)."""
    digits = len(value.lstrip("+-"))
    if digits > MAX_INT_DIGITS:
        raise yaml.constructor.ConstructorError(
            None, None, f"integer of {digits} digits is too long (at most {MAX_INT_DIGITS})",
            node.start_mark)
    return int(value, 10)


_MERGE_TAG = "tag:yaml.org,2002:merge"
_NULL_TAG = "tag:yaml.org,2002:null"
_BOOL_TAG, _INT_TAG, _FLOAT_TAG = ("tag:yaml.org,2002:bool", "tag:yaml.org,2002:int",
                                   "tag:yaml.org,2002:float")
#: The YAML 1.2 core schema's forms (ints decimal only), in resolution order: a plain scalar
#: matching none of them, nor null or the merge key, is text.
CORE_FORMS = {
    _BOOL_TAG: re.compile(r"true|True|TRUE|false|False|FALSE"),
    _INT_TAG: re.compile(r"[-+]?[0-9]+"),
    _FLOAT_TAG: re.compile(r"[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                           r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN)"),
}
_FIRST_CHARS = {_BOOL_TAG: "tTfF", _INT_TAG: "-+0123456789", _FLOAT_TAG: "-+.0123456789"}
# Of the YAML 1.1 resolvers keep null and merge only; then the core forms, int before float.
StrictLoader.yaml_implicit_resolvers = {
    first: [(tag, form) for tag, form in resolvers if tag in (_NULL_TAG, _MERGE_TAG)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
for _tag, _form in CORE_FORMS.items():
    StrictLoader.add_implicit_resolver(_tag, re.compile(rf"(?:{_form.pattern})\Z"),
                                       list(_FIRST_CHARS[_tag]))
    StrictLoader.add_constructor(_tag, StrictLoader.construct_core_scalar)


def parse_yaml(text: str, source: str) -> Any:
    """Parse YAML text with the safe :class:`StrictLoader`, refusing oversized text or trees
    (too many nodes once aliases are expanded, or nested too deeply to parse)."""
    if len(text.encode("utf-8")) > MAX_FILE_BYTES:
        raise ConfigError(source, f"larger than {MAX_FILE_BYTES} bytes")
    try:
        tree = yaml.load(text, Loader=StrictLoader)  # a SafeLoader: no arbitrary objects
        size = _tree_size(tree, {})
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise ConfigError(source, f"{problem}{where}") from None
    except RecursionError:
        raise ConfigError(source, "nested too deeply") from None
    if size > MAX_NODES:
        raise ConfigError(source, f"expands to more than {MAX_NODES} YAML nodes")
    return tree


def _tree_size(node: Any, seen: dict[int, int]) -> int:
    """Nodes in the fully expanded tree; memoized by identity, so aliases cost nothing here."""
    if not isinstance(node, dict | list):
        return 1
    if id(node) in seen:
        return seen[id(node)]
    seen[id(node)] = MAX_NODES + 1  # a cycle (recursive alias) counts as too large
    children = node.values() if isinstance(node, dict) else node
    size = 1
    for child in children:
        size += _tree_size(child, seen)
        if size > MAX_NODES:
            break
    seen[id(node)] = size
    return size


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
