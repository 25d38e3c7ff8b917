"""Parsing YAML config and job files safely, and naming places in them by key path.

The text (a regular file only, size-limited: :mod:`cfstream.textfile`) is parsed with PyYAML's
safe loader only, made stricter (see :class:`StrictLoader`): a key given twice is an error, and
plain scalars are typed by the YAML 1.2 core schema, so ``1:30``, ``0x2``, ``1_0`` or ``yes``
stay text. The parsed tree is size-limited too (anchors and aliases could otherwise expand a
small file into a huge tree). What the tree must hold is :mod:`cfstream.schema`'s job.

This module imports neither pydantic nor anything of cfstream above the error tree: what reads
a file without validating it stays light.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from cfstream.errors import ConfigError
from cfstream.textfile import MAX_FILE_BYTES

#: Largest parsed tree accepted (scalars + containers, aliases counted at every use).
MAX_NODES = 20_000
#: Longest integer accepted by the parser (digits). Far beyond any float (309 digits), so the
#: key's own check still names a too-large number; below Python's int-conversion limit (4300).
MAX_INT_DIGITS = 1000
#: Deepest nesting of flow lists and mappings (``[...]``, ``{...}``) accepted (a config's
#: deepest key is 7 levels down).
MAX_DEPTH = 64


def join(path: str, key: str | int) -> str:
    """The key path of ``key`` inside ``path``: ``a.b`` for names, ``a[0]`` for indices (the
    dotted paths every error about a file's content names). A name holding a character that
    does not print (a newline, a form feed, an escape sequence) is shown quoted with it
    escaped: the error stays one line, and a file cannot write to the terminal through it."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not key.isprintable():
        key = repr(key)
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

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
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
        _check_depth(text, source)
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


_OPENS = (yaml.FlowSequenceStartToken, yaml.FlowMappingStartToken)
_CLOSES = (yaml.FlowSequenceEndToken, yaml.FlowMappingEndToken)


def _check_depth(text: str, source: str) -> None:
    """Refuse text whose flow collections (``[...]``, ``{...}``) nest deeper than MAX_DEPTH,
    found by scanning its tokens and stopping there: PyYAML's scanner slows with the square
    of the flow depth (a 6 KB job of 3000 ``[`` took 14 s to refuse), so it is bounded before
    the text is parsed. Block nesting needs indentation, so the size limit bounds it (to
    about 360 levels). Text whose brackets, quoted ones too, nest at most MAX_DEPTH deep
    needs no scan."""
    if _bracket_depth(_BRACKETS.sub("", text)) <= MAX_DEPTH:
        return
    depth = 0
    for token in yaml.scan(text, Loader=StrictLoader):
        if isinstance(token, _OPENS):
            depth += 1
            if depth > MAX_DEPTH:
                raise ConfigError(source, f"nested too deeply (more than {MAX_DEPTH} levels, "
                                          f"at line {token.start_mark.line + 1})")
        elif isinstance(token, _CLOSES):
            depth -= 1


_BRACKETS = re.compile(r"[^\[\]{}]+")


def _bracket_depth(brackets: str) -> int:
    """How deep ``brackets`` (only ``[]{}``) nest, at most."""
    depth = deepest = 0
    for char in brackets:
        depth = depth + 1 if char in "[{" else max(0, depth - 1)
        deepest = max(deepest, depth)
    return deepest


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
