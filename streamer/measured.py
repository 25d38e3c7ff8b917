"""Writing measured modes into a config (``cfstream identify --write-config``), keeping its
comments, its order and its anchors: ruamel.yaml's round trip, the well-kept library for it.

The axis's ``modes`` become the measured frequencies (rad/s) and ``damping`` their damping
ratios, with a comment saying where they came from. Where the modes were ``{crane: ...}`` and
the axis's simulated plant carried that crane (it named none of its own), the crane moves into
the plant's section, so that the plant still simulates it. The written text must still load
with cfstream's strict YAML 1.2 loader and validate as a config, or nothing is written; it
replaces the file atomically, through :func:`cfstream.outfile.open_output` (a FIFO or a device
swapped in is refused, never blocks), fsync'd, with the file's own permissions.
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from typing import Any

from cfstream.drivers.plant_settings import plant_path
from cfstream.errors import ConfigError
from cfstream.outfile import open_output
from cfstream.streamer.config import parse_config
from cfstream.streamer.durable import fsync_directory
from cfstream.textfile import read_text
from cfstream.yamlfile import parse_yaml

#: Significant digits written for a measured frequency or damping ratio.
DIGITS = 6


def write_measured(path: str, axis: str, modes: Sequence[float], damping: Sequence[float],
                   note: str) -> str:
    """Put ``modes`` (rad/s) and ``damping`` into axis ``axis`` of the config at ``path``,
    ``note`` as the comment on ``modes``; returns the text written. ConfigError naming
    ``--axis`` or the file when it cannot."""
    from ruamel.yaml import YAML
    from ruamel.yaml.comments import CommentedSeq
    from ruamel.yaml.error import YAMLError

    yaml = YAML()  # round trip: comments, order, anchors kept
    yaml.width = 100
    try:
        tree = yaml.load(read_text(path, "config"))
    except YAMLError as exc:
        raise ConfigError(path, f"cannot be read back for writing: {exc}") from None
    axes: Any = tree.get("axes") if hasattr(tree, "get") else None
    if not hasattr(axes, "get") or axis not in axes:
        raise ConfigError("--axis", f"no axis {axis!r} in {path}")
    section = axes[axis]
    old = section.get("modes")
    if hasattr(old, "get") and "crane" in old:
        _keep_the_plant_crane(section.get("drive"), old["crane"])
    section["modes"] = _flow(CommentedSeq(), modes)
    if "damping" in section:
        section["damping"] = _flow(CommentedSeq(), damping)
    else:
        section.insert(list(section).index("modes") + 1, "damping",
                       _flow(CommentedSeq(), damping))
    section.yaml_add_eol_comment(note, "modes")
    out = io.StringIO()
    yaml.dump(tree, out)
    text = out.getvalue()
    parse_config(parse_yaml(text, path), path)  # what cfstream will load, or nothing written
    with open_output(path, "--write-config", mode=os.stat(path).st_mode & 0o777,
                     sync=True) as stream:  # the user's config: it must survive a power loss
        stream.write(text.encode("utf-8"))
    fsync_directory(os.path.dirname(os.path.realpath(path)))
    return text


def _flow(seq: Any, values: Sequence[float]) -> Any:
    """``values`` rounded to DIGITS significant digits, as a one-line ``[a, b]`` list."""
    seq.extend(float(f"{v:.{DIGITS}g}") for v in values)
    seq.fa.set_flow_style()
    return seq


def _keep_the_plant_crane(drive: Any, crane: Any) -> None:
    """Give the drive's simulated plant the crane it carried from the axis's modes, unless it
    names its own (drivers.plant_settings.with_crane's rule, made explicit)."""
    if not hasattr(drive, "get") or (path := plant_path(drive)) is None:
        return
    node = drive
    for key in path:
        node = node[key]
    if "crane" not in node:
        at = list(node).index("kind") + 1 if "kind" in node else 0
        node.insert(at, "crane", crane)
