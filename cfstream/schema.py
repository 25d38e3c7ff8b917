"""The one validator of config, job and drive settings: pydantic models, one error formatter.

Every mapping of a file is a :class:`Section` model: strict types (``"1"`` is no number, ``true``
no integer), unknown keys refused (Klipper's ``check_unused``: a typo is an error, not an
ignored option), frozen. A missing mapping or an empty one (``realtime:``) takes every default.
Each key states its description and unit once (:func:`setting`); the reference in
docs/reference/ and the JSON Schema files are generated from them (``cfstream.streamer.reference``).

:func:`validate` turns pydantic's errors into the project's :class:`ConfigError`, worded as
before pydantic: the dotted key path at fault and the file (``axes.trolley.limits.v_max: must
be > 0, got -1 (config.yaml)``). The first error is the message (the CLI prints one line, exit
code 2); the others ride along in ``others``. An unknown key comes first, so that a typo is
reported as itself, not as the missing key it was meant to be.

Reading and parsing the file is :mod:`cfstream.textfile`'s and :mod:`cfstream.yamlfile`'s job,
neither of which imports pydantic.
"""

from __future__ import annotations

import functools
import types
from collections.abc import Iterable, Mapping, Sequence
from typing import Annotated, Any, TypeVar, Union, get_args, get_origin, overload

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    GetCoreSchemaHandler,
    GetJsonSchemaHandler,
    Tag,
    TypeAdapter,
    ValidationError,
    ValidationInfo,
    model_validator,
)
from pydantic.config import JsonDict
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import PydanticCustomError, PydanticUndefined, core_schema

from cfstream.errors import ConfigError
from cfstream.yamlfile import join

#: Largest magnitude of a whole-number key (the C int the OS calls and Python's containers take):
#: every ``int`` key states bounds within it (a test checks that none is left unbounded).
MAX_WHOLE = 2**31 - 1
#: The error type of the checks written here and in the models (worded by their own message).
CHECK = "cfstream"


class Section(BaseModel):
    """One mapping of a config, job or drive section: the base of every model.

    Strict (no coercion), unknown keys refused, frozen, no infinities or NaN. ``null`` or an
    empty mapping stands for a section of defaults; keys must be text.
    """

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _mapping(cls, value: Any) -> Any:
        return mapping(value)

    @classmethod
    def known_keys(cls) -> list[str]:
        """The keys this section takes, sorted (named when an unknown one is refused)."""
        return sorted(cls.model_fields)


def mapping(value: Any) -> Any:
    """A parsed mapping as a dict whose keys are text, None as an empty one; anything else as
    it is, for pydantic to refuse as "must be a mapping"."""
    if value is None:
        return {}
    if isinstance(value, Mapping):
        for name in value:
            if not isinstance(name, str):
                raise problem("keys must be text", str(name))
        return dict(value)
    return value


def setting(description: str, default: Any = PydanticUndefined, *, unit: str | None = None,
            derived: str | None = None, **constraints: Any) -> Any:
    """A key's ``Field``: its description and unit (written once: the generated reference and
    JSON Schema show them), default (none: required) and bounds (``gt=0``, ``le=99``...).
    ``derived`` words a default that follows from other values (``"period / 2"``); the key's
    default is then None, filled in by the code that knows them."""
    extra: JsonDict = {name: value for name, value in (("unit", unit), ("derived", derived))
                       if value}
    return Field(default, description=description, json_schema_extra=extra or None,
                 **constraints)


class _NotNull:
    """Marks ``X | None`` as a key that may be left out (None: its default is derived, e.g. from
    the axis) but not given as null: ``distance:`` without a value is refused, not taken for
    "no distance". Validated, and shown in the JSON Schema, as ``X``."""

    def __get_pydantic_core_schema__(self, source: Any,
                                     handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        (kind,) = [arg for arg in get_args(source) if arg is not type(None)]
        return handler(kind)


#: ``Annotated[float | None, NOT_NULL] = None``: optional, but never null (:class:`_NotNull`).
NOT_NULL = _NotNull()

#: Non-empty text.
Text = Annotated[str, Field(min_length=1)]


def problem(message: str, *at: str | int) -> PydanticCustomError:
    """The error a model's own check raises: ``message`` about the key ``at`` (a key path
    relative to the model: ``problem("is moved twice", "moves", 1, "axis")``)."""
    return PydanticCustomError(CHECK, "{message}", {"message": message, "at": at})


class OneOf:
    """``Annotated[str, OneOf(values)]``: text that must be one of ``values`` (an enum in the
    JSON Schema; the values are read when the model is built)."""

    def __init__(self, values: Iterable[str]) -> None:
        self.values = tuple(values)

    def __get_pydantic_core_schema__(self, source: Any,
                                     handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        return core_schema.no_info_after_validator_function(self._check, handler(source))

    def __get_pydantic_json_schema__(self, schema: core_schema.CoreSchema,
                                     handler: GetJsonSchemaHandler) -> JsonSchemaValue:
        return {**handler(schema), "enum": list(self.values)}

    def _check(self, value: str) -> str:
        if value not in self.values:
            raise problem(f"must be one of {', '.join(self.values)}, got {value!r}")
        return value


def tagged(value: Any, tags: Sequence[str]) -> str | None:
    """The tag of a mapping with exactly one of ``tags``' keys (a section given in one of
    several forms, ``{hz: [...]}`` or ``{crane: {...}}``), else None."""
    if not isinstance(value, Mapping):
        return None
    given = [tag for tag in tags if tag in value]
    return given[0] if len(given) == 1 else None


def context(info: ValidationInfo, name: str) -> Any:
    """The value ``name`` that :func:`validate` was given as context for a model's checks."""
    values = info.context or {}
    if name not in values:
        raise TypeError(f"validated without {name!r} in the context")
    return values[name]


S = TypeVar("S", bound=Section)


@overload
def validate(kind: type[S], tree: Any, *, key: str = "", source: str | None = None,
             context: Mapping[str, Any] | None = None) -> S: ...
@overload
def validate(kind: Any, tree: Any, *, key: str = "", source: str | None = None,
             context: Mapping[str, Any] | None = None) -> Any: ...
def validate(kind: Any, tree: Any, *, key: str = "", source: str | None = None,
             context: Mapping[str, Any] | None = None) -> Any:
    """``tree`` (parsed YAML) validated as ``kind`` (a Section or an annotated type), or the
    ConfigError naming the first error's key path under ``key`` and, when given, the file
    ``source``; ``context`` reaches the models' checks (the config a job is checked against,
    a drive's period)."""
    try:
        return _adapter(kind).validate_python(tree, strict=True, context=context)
    except ValidationError as exc:
        errors = sorted(exc.errors(include_url=False), key=lambda e: e["type"] != "extra_forbidden")
        first, *others = (_config_error(kind, error, key, source) for error in errors)
        raise ConfigError(first.key, first.reason, others) from None


@functools.cache
def _adapter(kind: Any) -> TypeAdapter[Any]:
    return TypeAdapter(kind)


def _config_error(kind: Any, error: Any, key: str, source: str | None) -> ConfigError:
    """One pydantic error as a ConfigError: key path and message as the file's reader words it."""
    parts, section = _locate(kind, error["loc"])
    path = key
    for part in (*parts, *(error.get("ctx") or {}).get("at", ())):  # a check's key: a file path
        path = join(path, part)
    message = _message(error, section)
    if not path:
        return ConfigError(source or "", message)
    return ConfigError(path, f"{message} ({source})" if source else message)


def _message(error: Any, section: type[Section] | None) -> str:
    kind, value, ctx = error["type"], error["input"], error.get("ctx") or {}
    if kind == CHECK:
        return str(error["msg"])
    if kind == "missing":
        return "is required"
    if kind == "extra_forbidden":
        known = ", ".join(section.known_keys()) if section else "none"
        return f"unknown key (known here: {known})"
    if isinstance(value, int) and not isinstance(value, bool) and _beyond_float(value):
        wording = "must be finite"  # whatever the bound: no float holds it
    elif kind in _BOUNDS:
        wording = f"must be {_BOUNDS[kind]} {_bound(ctx[_BOUND_KEYS[kind]])}"
    else:
        wording = _WORDS.get(kind) or error["msg"]
    return f"{wording}, got {describe(value)}"


def _beyond_float(value: int) -> bool:
    try:
        float(value)
    except OverflowError:
        return True
    return False


def _bound(value: float) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


_BOUNDS = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<",
           "less_than_equal": "<="}
_BOUND_KEYS = {"greater_than": "gt", "greater_than_equal": "ge", "less_than": "lt",
               "less_than_equal": "le"}
#: pydantic's error types in the project's words (``, got <the value>`` follows).
_WORDS = {
    "finite_number": "must be finite", "float_type": "must be a number",
    "int_type": "must be a whole number", "bool_type": "must be true or false",
    "string_type": "must be non-empty text", "string_too_short": "must be non-empty text",
    "model_type": "must be a mapping", "dict_type": "must be a mapping",
    "list_type": "must be a non-empty list", "too_short": "must be a non-empty list",
}


def _locate(kind: Any, loc: Sequence[str | int]) -> tuple[list[str | int], type[Section] | None]:
    """The key path that pydantic's ``loc`` names in ``kind`` (the tags of a section given in
    one of several forms taken out), and the Section holding its last key."""
    parts: list[str | int] = []
    section = None
    for part in loc:
        kind = _unwrapped(kind)
        forms = _forms(kind)
        if forms is not None:  # ``part`` is the tag naming the form; not a key of the file
            kind = forms.get(str(part))
            continue
        section = kind if isinstance(kind, type) and issubclass(kind, Section) else None
        if section is not None:
            field = section.model_fields.get(str(part))
            kind = field.annotation if field is not None else None
        elif get_origin(kind) in (list, tuple):
            kind = get_args(kind)[0]
        elif get_origin(kind) is dict:
            kind, part = get_args(kind)[1], str(part)
        else:
            kind = None
        parts.append(part)
    return parts, section


def _unwrapped(kind: Any) -> Any:
    """``kind`` without Annotated's metadata and without ``| None``."""
    while True:
        if get_origin(kind) is Annotated:
            kind = get_args(kind)[0]
        elif get_origin(kind) in (Union, types.UnionType) and type(None) in get_args(kind):
            rest = [arg for arg in get_args(kind) if arg is not type(None)]
            kind = rest[0] if len(rest) == 1 else Union[tuple(rest)]  # noqa: UP007
        else:
            return kind


def _forms(kind: Any) -> dict[str, Any] | None:
    """The members of a union of tagged forms by tag, or None when ``kind`` is not one."""
    if get_origin(kind) not in (Union, types.UnionType):
        return None
    forms = {}
    for member in get_args(kind):
        tags = [m for m in getattr(member, "__metadata__", ()) if isinstance(m, Tag)]
        if not tags:
            return None
        forms[tags[0].tag] = member
    return forms


def describe(value: Any) -> str:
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


def shown(value: Any) -> str:
    """``repr(value)`` for an error message, at most 40 characters; a longer integer as its
    digit count (cut short, it would read as a smaller number)."""
    text = repr(value)
    if isinstance(value, int) and len(text) > 40:
        return f"an integer of {len(text.lstrip('-'))} digits"
    return text[:40]

