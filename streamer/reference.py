"""Generate the config and job reference from the one schema: docs/reference/config.md,
jobs.md, and the JSON Schema files config.schema.json and job.schema.json (editor completion);
and the OPC UA gateway's settings and users files: opcua.md, opcua-users.md.

    python -m cfstream.streamer.reference [--check] [--output docs/reference]

Every key's type, unit, default, bounds and description come from the models
(:mod:`cfstream.streamer.config`, :mod:`cfstream.streamer.jobs`, each built-in driver's
settings: :data:`DRIVE_SETTINGS`, and :mod:`cfstream.streamer.opcua_config`), where they are
written once. ``--check`` writes nothing and
exits 1 when a file differs from what the schema gives (tests/streamer/test_reference.py runs
it). Nothing at run time imports this module.
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pydantic import TypeAdapter
from pydantic.json_schema import models_json_schema

from cfstream.drivers.can_config import CanSection
from cfstream.drivers.plant_settings import PlantSection
from cfstream.outfile import open_output
from cfstream.schema import Section
from cfstream.streamer.config import ConfigFile
from cfstream.streamer.jobs import JobFile
from cfstream.streamer.opcua_config import GatewayFile, UsersFile

#: The settings schema of each built-in driver, by its ``kind``.
DRIVE_SETTINGS: dict[str, type[Section]] = {"plant": PlantSection, "can": CanSection}
#: Where the files go, relative to the repository.
OUTPUT = Path("docs/reference")
#: The suffix of a driver's settings in the config's JSON Schema, ``kind`` added.
_DRIVE = "Drive"
_DIALECT = "https://json-schema.org/draft/2020-12/schema"
_GENERATED = ("Generated from the schema by `python -m cfstream.streamer.reference`; do not "
              "edit (a test fails when this file and the schema differ).")


def config_schema() -> dict[str, Any]:
    """The JSON Schema of a config file; a drive's keys are its driver's (by ``kind``)."""
    roots: list[type[Section]] = [ConfigFile, *DRIVE_SETTINGS.values()]
    _, top = models_json_schema([(model, "validation") for model in roots])
    defs = top["$defs"]
    drive = defs["DriveSection"]
    drive["allOf"] = []
    for kind, model in DRIVE_SETTINGS.items():
        name = model.__name__ + _DRIVE
        settings = copy.deepcopy(defs[model.__name__])
        settings["properties"] = {"kind": {"const": kind, "description": "this driver"},
                                  **settings["properties"]}
        settings["required"] = ["kind", *settings.get("required", [])]
        defs[name] = settings
        drive["allOf"].append({"if": {"properties": {"kind": {"const": kind}},
                                      "required": ["kind"]},
                               "then": {"$ref": f"#/$defs/{name}"}})
    schema: dict[str, Any] = _tidy({"$schema": _DIALECT, **defs.pop("ConfigFile"), "$defs": defs})
    return schema


def settings_schema(model: type[Section]) -> dict[str, Any]:
    """The JSON Schema of a settings file of one model (the OPC UA gateway's)."""
    schema: dict[str, Any] = _tidy({"$schema": _DIALECT, **model.model_json_schema()})
    return schema


def job_schema() -> dict[str, Any]:
    """The JSON Schema of a job file."""
    schema: dict[str, Any] = _tidy({
        "$schema": _DIALECT, "title": "cfstream job",
        "description": "One move at the top level, or several in `moves`.",
        **TypeAdapter(JobFile).json_schema()})
    return schema


def _tidy(node: Any) -> Any:
    """The schema without pydantic's generated property titles, nor a default of null where
    null is not a value (a key left out whose default is derived, or that is optional)."""
    if isinstance(node, list):
        return [_tidy(item) for item in node]
    if not isinstance(node, dict):
        return node
    nullable = {"type": "null"} in node.get("anyOf", [])
    tidy = {key: _tidy(value) for key, value in node.items()
            if not (key == "default" and value is None and not nullable)}
    for prop in tidy.get("properties", {}).values():
        prop.pop("title", None)
    return tidy


# -- Markdown ------------------------------------------------------------------------------------

def markdown(title: str, intro: str, schema: dict[str, Any]) -> str:
    """The reference of ``schema``: one table per section, each headed by its key path."""
    defs = schema.get("$defs", {})
    lines = [f"# {title}", "", _GENERATED, "", intro, ""]
    placed: dict[str, str] = {}
    for heading, section in list(_sections(schema, "", "top level", defs, placed)):
        lines += [f"## {heading}", ""]  # all placed first: a table names where others are
        if section.get("description"):
            lines += [_text(section["description"]), ""]
        if "properties" in section:
            lines += [*_table(section, placed), ""]
    return "\n".join(lines).rstrip() + "\n"


def _sections(section: dict[str, Any], path: str, heading: str, defs: dict[str, Any],
              placed: dict[str, str]) -> Iterator[tuple[str, dict[str, Any]]]:
    """(heading, section) of ``section`` and of every section below it, each shown once (at
    the first key path it is met at; other places refer to it)."""
    yield heading, section
    nested = [(sub_path, ref, label) for key, prop in section.get("properties", {}).items()
              for sub_path, ref, label in _refs(prop, _join(path, key), defs)]
    nested += _refs(section, path, defs, forms_only=True)
    for rule in section.get("allOf", []):  # a drive: its driver's keys, by kind
        kind = rule["if"]["properties"]["kind"]["const"]
        nested.append((path, rule["then"]["$ref"], f" (kind: {kind})"))
    for sub_path, ref, label in nested:
        name = ref.rsplit("/", 1)[-1]
        if name not in placed:
            placed[name] = sub_heading = f"`{sub_path}`{label}" if sub_path else f"top level{label}"
            placed.setdefault(name.removesuffix(_DRIVE), sub_heading)
            yield from _sections(defs[name], sub_path, sub_heading, defs, placed)


def _refs(prop: dict[str, Any], path: str, defs: dict[str, Any],
          forms_only: bool = False) -> list[tuple[str, str, str]]:
    """(key path, $ref, heading label) of the sections a key's value holds: itself, one of
    several forms (labelled by the keys that form requires), a list's items, a mapping's
    values; with ``forms_only``, the forms alone (a job's top level)."""
    found = []
    if "$ref" in prop and not forms_only:
        found.append((path, prop["$ref"], ""))
    for form in prop.get("oneOf", []):  # a section given in one of several forms
        if "$ref" in form:
            required = defs[form["$ref"].rsplit("/", 1)[-1]].get("required", [])
            found.append((path, form["$ref"], "".join(f" with `{key}`" for key in required)))
    for option in prop.get("anyOf", []):  # e.g. a section or null
        found += _refs(option, path, defs)
    if "items" in prop and not forms_only:
        found += _refs(prop["items"], f"{path}[i]", defs)
    if isinstance(prop.get("additionalProperties"), dict) and not forms_only:
        found += _refs(prop["additionalProperties"], f"{path}.<name>", defs)
    return found


def _table(section: dict[str, Any], placed: dict[str, str]) -> list[str]:
    required = set(section.get("required", []))
    rows = ["| key | type | unit | default | bounds | description |",
            "| --- | --- | --- | --- | --- | --- |"]
    for key, prop in section.get("properties", {}).items():
        cells = [f"`{key}`", _type(prop, placed), prop.get("unit", ""),
                 _default(prop, key in required), _bounds(prop), _text(prop.get("description", ""))]
        rows.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")
    return rows


def _type(prop: dict[str, Any], placed: dict[str, str]) -> str:
    if "const" in prop:
        return f"`{prop['const']}`"
    if "enum" in prop:
        return "one of " + ", ".join(f"`{value}`" for value in prop["enum"])
    if "$ref" in prop:
        return f"mapping: {placed[prop['$ref'].rsplit('/', 1)[-1]]}"
    forms = prop.get("oneOf", []) + prop.get("anyOf", [])
    if forms:
        return " or ".join(_type(form, placed) for form in forms)
    kind = prop.get("type")
    if kind == "array":
        item = prop["items"]
        bounds = _bounds(item)
        return f"list of {_type(item, placed)}" + (f" ({bounds})" if bounds else "")
    if kind == "object" and isinstance(prop.get("additionalProperties"), dict):
        return f"mapping of names to {_type(prop['additionalProperties'], placed)}"
    return _TYPES.get(str(kind), str(kind))


_TYPES = {"number": "number", "integer": "integer", "boolean": "true/false", "string": "text",
          "null": "null", "object": "mapping"}


def _default(prop: dict[str, Any], required: bool) -> str:
    if required:
        return "required"
    if "derived" in prop:
        return str(prop["derived"])
    if "default" not in prop:
        return ""
    if isinstance(prop["default"], dict):
        return "its defaults"
    return f"`{json.dumps(prop['default'])}`"


def _bounds(prop: dict[str, Any]) -> str:
    bounds = [f"{symbol} {prop[name]}" for name, symbol in _LIMITS if name in prop]
    if 1 in (prop.get("minItems"), prop.get("minLength"), prop.get("minProperties")):
        bounds.append("non-empty")
    return ", ".join(bounds)


_LIMITS = (("exclusiveMinimum", ">"), ("minimum", ">="), ("exclusiveMaximum", "<"),
           ("maximum", "<="))


def _text(text: str) -> str:
    """A docstring or description in Markdown: one line, ``code`` as `code`."""
    return " ".join(text.split()).replace("``", "`")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


# -- the files -----------------------------------------------------------------------------------

def documents() -> dict[str, str]:
    """The reference files by name, as the schema gives them."""
    config, job = config_schema(), job_schema()
    return {
        "config.md": markdown(
            "Config reference", "The keys of a config file (`config.yaml`): the tick period, the "
            "real-time options, the watchdog and the axes. Unknown keys are errors; every error "
            "names its key path. A drive's keys depend on its `kind`: each built-in driver's "
            "are listed below its `kind`. JSON Schema: `config.schema.json`.", config),
        "jobs.md": markdown(
            "Job reference", "The keys of a job file: one move at the top level, or several "
            "axes at once in `moves` (each item a move's keys, distinct axes). What a move "
            "leaves out comes from its axis's config. JSON Schema: `job.schema.json`.",
            job),
        "opcua.md": markdown(
            "OPC UA gateway reference", "The keys of the OPC UA gateway's settings file "
            "(`cfstream opcua --config opcua.yaml`, see [../opcua.md](../opcua.md)). File "
            "names are relative to the settings file's folder.", settings_schema(GatewayFile)),
        "opcua-users.md": markdown(
            "OPC UA users file reference", "The keys of the users file that the gateway's "
            "`security.users_file` names (mode 0600: the gateway refuses a file that group or "
            "others may read).", settings_schema(UsersFile)),
        "config.schema.json": json.dumps(config, indent=2) + "\n",
        "job.schema.json": json.dumps(job, indent=2) + "\n",
    }


def stale(output: Path) -> list[str]:
    """The files under ``output`` that differ from what the schema gives (or are missing)."""
    return [name for name, text in documents().items()
            if not (output / name).is_file() or (output / name).read_text() != text]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m cfstream.streamer.reference",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 when a file is stale")
    parser.add_argument("--output", type=Path, default=OUTPUT, metavar="DIR",
                        help=f"where the files are (default: {OUTPUT})")
    args = parser.parse_args(argv)
    if args.check:
        names = stale(args.output)
        for name in names:
            print(f"{args.output / name} is stale: run python -m cfstream.streamer.reference",
                  file=sys.stderr)
        return 1 if names else 0
    args.output.mkdir(parents=True, exist_ok=True)
    for name, text in documents().items():
        with open_output(str(args.output / name), "--output") as stream:
            stream.write(text.encode("utf-8"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
