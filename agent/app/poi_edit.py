"""Adding POIs and template images to a robot config file in place, keeping its comments and layout.

PyYAML cannot write a file back with its comments, so the edit is made in the text: the file, once it loads, is
composed (parsed to nodes with their positions, nothing constructed) to find where the list to add to is, and the
new entries are written there in the file's own indentation. Before the file is replaced (atomically: a temporary
file beside it, then os.replace) the edited text must load and be the old config plus exactly what was added.
"""

from __future__ import annotations

import dataclasses
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import Any, Sequence

import cv2
import yaml

from agent.app.robot_config import RobotConfigFile, load_robot_config
from agent.config import PoiConfig
from agent.kernel.config_error import MISSING, ConfigError

INDENT = 2  # of a list the edit starts (`pois: []` becoming a block list), past its key
MIN_TEMPLATE_SIDE_PX = 8  # what the POI matcher accepts


def add_poi(path: Path, poi: PoiConfig) -> int:
    """Append `poi` to the file's `pois:`; returns its index there. A duplicate name is refused."""
    cfg = load_robot_config(path)
    for i, other in enumerate(cfg.pois):
        if other.name == poi.name:
            raise ConfigError(str(path), f"pois[{i}].name", poi.name, "a POI of that name exists already")
    text = _read(path)
    root = _compose(text)
    edited = _append(text, root, "pois", [_poi_data(poi)])
    _replace_checked(path, edited, dataclasses.replace(cfg, pois=cfg.pois + (poi,)))
    return len(cfg.pois)


def add_templates(path: Path, name: str, templates: Sequence[str]) -> PoiConfig:
    """Append `templates` (as the file refers to them) to the `templates:` of the POI `name`; returns that POI."""
    cfg = load_robot_config(path)
    index = poi_index(cfg, name)
    text = _read(path)
    poi_node = _value(_compose(text), "pois").value[index]
    edited = _append(text, poi_node, "templates", list(templates))
    poi = dataclasses.replace(cfg.pois[index], templates=cfg.pois[index].templates + tuple(templates))
    _replace_checked(path, edited, dataclasses.replace(cfg, pois=cfg.pois[:index] + (poi,) + cfg.pois[index + 1:]))
    return poi


def poi_index(cfg: RobotConfigFile, name: str) -> int:
    """Where the POI `name` is in `cfg.pois`; a ConfigError naming the known ones when it is not there."""
    for i, poi in enumerate(cfg.pois):
        if poi.name == name:
            return i
    known = ", ".join(repr(p.name) for p in cfg.pois) or "none (add one with `gope poi add`)"
    raise ConfigError(cfg.source, "pois", name, f"no POI of that name; known: {known}")


def template_reference(config: Path, image: Path) -> str:
    """How the config refers to a template image: relative to the config's folder (where the loader resolves it)
    when it lies below it, else absolute. The image must be one OpenCV reads, large enough to match against."""
    if not image.is_file():
        raise ConfigError(str(image), "", MISSING, "template image not found")
    picture = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if picture is None:
        raise ConfigError(str(image), "", MISSING, "not an image (OpenCV cannot read it)")
    if min(picture.shape[:2]) < MIN_TEMPLATE_SIDE_PX:
        raise ConfigError(str(image), "", MISSING, f"{picture.shape[1]}x{picture.shape[0]} px is too small for a "
                                                   f"template (at least {MIN_TEMPLATE_SIDE_PX} x "
                                                   f"{MIN_TEMPLATE_SIDE_PX})")
    folder, absolute = config.resolve().parent, image.resolve()
    return str(absolute.relative_to(folder)) if absolute.is_relative_to(folder) else str(absolute)


# --- the file ----------------------------------------------------------------------------------------------------

def _read(path: Path) -> str:
    # the file just loaded, so it is UTF-8 and small; newline="" keeps a Windows file's line ends as they are
    with open(path, encoding="utf-8", newline="") as f:
        return f.read()


def _compose(text: str) -> yaml.MappingNode:
    # Nodes only, with where each starts and ends in `text`: nothing is constructed, and the file has passed the
    # hardened loader already.
    return yaml.compose(text, Loader=yaml.SafeLoader)


def _replace_checked(path: Path, text: str, expected: RobotConfigFile) -> None:
    """Write `text` over `path` if it loads as `expected`, through a temporary file in the same folder."""
    target = path.resolve()  # a symlinked config: edit the file it points to, where templates resolve
    fd, temp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(temp, stat.S_IMODE(target.stat().st_mode))
        try:
            written = load_robot_config(temp)
        except ConfigError as exc:  # named after the file the user gave, which is left as it was
            raise ConfigError.of([ConfigError(str(path), p.key, p.value, f"{p.expected} (file not changed)")
                                  for p in exc.problems]) from None
        if written != expected:
            raise ConfigError(str(path), "pois", MISSING, "this file's layout defeats the in-place edit (it would "
                                                          "change more than asked); file not changed: edit it by hand")
        os.replace(temp, target)
    finally:
        if os.path.exists(temp):
            os.unlink(temp)


# --- the edit ----------------------------------------------------------------------------------------------------

def _value(mapping: yaml.MappingNode, key: str) -> yaml.Node | None:
    return next((v for k, v in mapping.value if k.value == key), None)


def _append(text: str, mapping: yaml.MappingNode, key: str, items: list[Any]) -> str:
    """`text` with `items` added at the end of the list at `mapping[key]`: a block list grows by block items, a
    flow list (`[a, b]`) by flow items; an empty or null one, or a missing key, becomes a block list (a flow one
    inside a flow mapping)."""
    newline = "\r\n" if "\r\n" in text else "\n"
    node = _value(mapping, key)
    if mapping.flow_style:
        if node is None:
            close = mapping.end_mark.index - 1  # the closing brace
            sep = ", " if mapping.value else ""
            return _splice(text, close, close, f"{sep}{key}: {_flow(items)}")
        if isinstance(node, yaml.ScalarNode):  # null
            return _splice(text, node.start_mark.index, node.end_mark.index, _flow(items))
    if isinstance(node, yaml.SequenceNode) and node.flow_style and node.value:
        close = node.end_mark.index - 1  # the closing bracket; a trailing comma needs none more
        sep = "" if text[:close].rstrip().endswith(",") else ", "
        return _splice(text, close, close, sep + ", ".join(_flow(v) for v in items))
    if isinstance(node, yaml.SequenceNode) and node.flow_style and mapping.flow_style:  # `[]` in a flow mapping
        return _splice(text, node.start_mark.index, node.end_mark.index, _flow(items))
    if isinstance(node, yaml.SequenceNode) and not node.flow_style:
        dash = node.start_mark.column
        offset = node.value[0].start_mark.column - dash
        lines = [line for v in items for line in _block_item(v, dash, offset)]
        return _insert_lines(text, _line_end(text, _content_end(node)), lines, newline)
    key_column = mapping.value[0][0].start_mark.column
    lines = [line for v in items for line in _block_item(v, key_column + INDENT, INDENT)]
    if node is None:
        at = _line_end(text, _content_end(mapping))
        return _insert_lines(text, at, [" " * key_column + f"{key}:"] + lines, newline)
    at = _line_end(text, node.end_mark.index)  # `key: []` or `key:` / `key: null`: the items go below it
    edited = _insert_lines(text, at, lines, newline)
    start, end = node.start_mark.index, node.end_mark.index
    if not text[end:at].strip():  # nothing after it on its line: no trailing blank either
        start = len(text[:start].rstrip(" "))
    return _splice(edited, start, end, "")


def _content_end(node: yaml.Node) -> int:
    """Where a node's own text ends: a block collection's end mark lies past the comments that follow it."""
    if isinstance(node, (yaml.MappingNode, yaml.SequenceNode)) and not node.flow_style and node.value:
        last = node.value[-1]
        return _content_end(last[1] if isinstance(last, tuple) else last)
    return node.end_mark.index


def _line_end(text: str, index: int) -> int:
    """The start of the line after the one `index` is on (past any comment there); `index` itself when it starts a
    line already (the end of a block scalar)."""
    if index == 0 or text[index - 1] == "\n":
        return index
    end = text.find("\n", index)
    return len(text) if end < 0 else end + 1


def _insert_lines(text: str, at: int, lines: list[str], newline: str) -> str:
    lead = newline if at == len(text) and text and not text.endswith("\n") else ""
    return _splice(text, at, at, lead + "".join(line + newline for line in lines))


def _splice(text: str, start: int, end: int, new: str) -> str:
    return text[:start] + new + text[end:]


# --- writing values ----------------------------------------------------------------------------------------------

def _poi_data(poi: PoiConfig) -> dict[str, Any]:
    """A POI as the file would hold it, without the keys left at their defaults."""
    data: dict[str, Any] = {"name": poi.name, "text": poi.text}
    if poi.templates:
        data["templates"] = list(poi.templates)
    if poi.sign_height_m is not None:
        data["sign_height_m"] = poi.sign_height_m
    if poi.map_pose is not None:
        data["map_pose"] = {"x_m": poi.map_pose.x_m, "y_m": poi.map_pose.y_m, "yaw_deg": poi.map_pose.yaw_deg}
    return data


def _block_item(value: Any, dash: int, offset: int) -> list[str]:
    """A list item's lines: `-` at column `dash`, its content `offset` further in; a mapping a key a line (a list
    under it a block list, a mapping under it a flow mapping, as the shipped configs write `mount:`)."""
    lead = " " * dash + "-" + " " * (offset - 1)
    if not isinstance(value, dict):
        return [lead + _flow(value)]
    inner = dash + offset
    lines = []
    for k, v in value.items():
        if isinstance(v, list):
            lines.append(" " * inner + f"{k}:")
            lines.extend(line for item in v for line in _block_item(item, inner + INDENT, INDENT))
        else:
            lines.append(" " * inner + f"{k}: {_flow(v)}")
    return [lead + lines[0][inner:]] + lines[1:]


def _flow(value: Any) -> str:
    """A value in flow style. Strings are always double-quoted, as JSON writes them (a JSON string is a YAML
    double-quoted scalar): `Lotte: Tour`, `yes`, `1.0`, quotes and any script stay strings, exactly."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_flow(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, float):
        # YAML 1.1 (PyYAML) reads `1e-05` as a string: a float needs its dot
        mantissa, e, exponent = repr(value).partition("e")
        return (mantissa if "." in mantissa else mantissa + ".0") + e + exponent
    return json.dumps(value)
