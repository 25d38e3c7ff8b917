"""Parsing a control request: bounded in size, depth, count and value ranges, never raising
anything but ValueError with a one-line reason.

A request comes from anyone in the socket's group, so its parser is outside input like a job
file: whatever the bytes, the daemon refuses them in one line and goes on. The JSON is parsed
by pydantic-core's parser (jiter, already a dependency through pydantic): it is not
recursive in Python, stops at a fixed nesting depth, refuses NaN and Infinity and lone
surrogate escapes (``"\\udcff"``, which is no character and could not be stored as text), and
refuses integers of more than 4300 digits. The standard library's ``json`` recursed until
RecursionError on ``[`` x 990 and took lone surrogates (issue 19: B1, B15). What is parsed
is then walked once (iteratively) for this protocol's own, tighter bounds.
"""

from __future__ import annotations

from typing import Any

from pydantic_core import from_json

#: the longest request line (bytes); a submitted job file is at most this
MAX_REQUEST_BYTES = 256 * 1024
#: arrays and objects nested deeper than this are refused (requests are flat objects)
MAX_DEPTH = 8
#: values (of any kind, keys included) in one request
MAX_VALUES = 1024
#: integers beyond +-MAX_INTEGER are refused (JSON numbers exact in a double)
MAX_INTEGER = 2 ** 53


def parse_request(data: bytes) -> dict[str, Any]:
    """The request object in ``data``; ValueError with a one-line reason when malformed."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError("request is not UTF-8") from None
    try:
        request = from_json(text, allow_inf_nan=False, cache_strings=False)
    except ValueError as exc:
        reason = str(exc)
        if "surrogate" in reason:
            raise ValueError(f"request holds a lone surrogate escape, which is not a "
                             f"character: {reason}") from None
        raise ValueError(f"request is not JSON: {reason}") from None
    if not isinstance(request, dict):
        raise ValueError("request must be a JSON object")
    _check_bounds(request)
    if not isinstance(request.get("op"), str):
        raise ValueError("request needs a string 'op'")
    return request


def _check_bounds(request: dict[str, Any]) -> None:
    """ValueError unless ``request`` is within MAX_DEPTH, MAX_VALUES and the number range.

    Walked with an explicit stack, not recursion: the parser's own depth limit (about 200)
    is far above MAX_DEPTH, and nothing here may recurse on a caller's nesting."""
    stack: list[tuple[Any, int]] = [(request, 1)]
    count = 0
    while stack:
        value, depth = stack.pop()
        count += 1
        if count > MAX_VALUES:
            raise ValueError(f"request holds more than {MAX_VALUES} values")
        if isinstance(value, dict | list):
            if depth > MAX_DEPTH:
                raise ValueError(f"request nested deeper than {MAX_DEPTH} levels")
            items = value.values() if isinstance(value, dict) else value
            count += len(value) if isinstance(value, dict) else 0  # the keys
            stack.extend((item, depth + 1) for item in items)
        elif isinstance(value, bool):
            continue
        elif isinstance(value, int) and abs(value) > MAX_INTEGER:
            raise ValueError(f"request holds an integer beyond +-2**53: {_digits(value)}")
        # floats: finite (allow_inf_nan=False refuses NaN and Infinity spelled out; a literal
        # too large for a double, 1e999, parses as inf)
        elif isinstance(value, float) and not abs(value) <= 1.7976931348623157e308:
            raise ValueError("request holds a number out of range (beyond a double)")


def _digits(value: int) -> str:
    """A huge integer shown by its size, not its 4 000 digits."""
    text = str(value)
    return text if len(text) <= 20 else f"{text[:8]}... ({len(text)} digits)"
