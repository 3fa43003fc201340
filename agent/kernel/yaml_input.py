"""Read a config or world file as YAML, refusing anything a hand-written config has no use for.

Every problem becomes one short `ConfigError` line naming the file and, where there is one, the line: binary or
non-UTF-8 bytes, oversized files, anchors and aliases (the "billion laughs" blow-up), deep nesting (RecursionError),
duplicate keys (PyYAML silently keeps the last), several documents, and values PyYAML's own constructors choke on.
Only the safe loader is used.
"""

from __future__ import annotations

import collections.abc
import stat
from pathlib import Path
from typing import Any

import yaml
from yaml.constructor import ConstructorError
from yaml.nodes import MappingNode, Node, ScalarNode
from yaml.reader import Reader

from agent.kernel.config_error import MISSING, ConfigError

MAX_BYTES = 1 << 20
"""Largest file read (1 MiB); shipped configs are under 12 KB, so this only stops runaway or wrong files."""

MAX_DEPTH = 64
"""Deepest nesting of mappings and lists; shipped configs nest 4 deep, and PyYAML recurses once per level."""

_MERGE_TAG = "tag:yaml.org,2002:merge"

# libyaml parses about 20 times faster than pure Python; the checks below use only events and constructed objects,
# which both parsers produce alike.
_SafeLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Refused(Exception):
    """Valid YAML that a config may not use. Not a ValueError, so `_Loader.construct_object` lets it through."""


def _line(mark: Any) -> int:
    return mark.line + 1


def _clip(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else text[:limit] + "…"


class _Loader(_SafeLoader):
    """SafeLoader that refuses duplicate and merge keys and reports bad scalars as YAML errors."""

    def construct_object(self, node: Node, deep: bool = False) -> Any:
        # PyYAML's scalar constructors raise plain exceptions on some inputs (`2001-13-01`, `!!int x`, `!!bool x`).
        try:
            return super().construct_object(node, deep=deep)
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError):
            kind = node.tag.rsplit(":", 1)[-1]
            shown = repr(_clip(node.value)) if isinstance(node, ScalarNode) else "this value"
            raise ConstructorError(None, None, f"{shown} is not a valid {kind}", node.start_mark) from None

    def construct_mapping(self, node: Node, deep: bool = False) -> Any:
        if isinstance(node, MappingNode):
            for key_node, _ in node.value:
                # Without aliases a merge can only pull in an inline mapping, which hides duplicate keys.
                if key_node.tag == _MERGE_TAG:
                    raise _Refused(f"YAML merge keys (<<) are not allowed (line {_line(key_node.start_mark)})")
            self.flatten_mapping(node)  # re-tags `=` keys as strings so they can be constructed below
            first_line: dict[Any, int] = {}
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=deep)  # cached: the base class reuses it
                if not isinstance(key, collections.abc.Hashable):
                    raise _Refused(f"a mapping key must be a single value, not a list or mapping "
                                   f"(line {_line(key_node.start_mark)})")
                if key in first_line:
                    raise _Refused(f"duplicate key {_clip(repr(key))} at line {_line(key_node.start_mark)} "
                                   f"(first at line {first_line[key]})")
                first_line[key] = _line(key_node.start_mark)
        return super().construct_mapping(node, deep=deep)


def _check_events(text: str, parser: type) -> None:
    """Refuse anchors, aliases, deep nesting and extra documents from the event stream, before anything is built:
    the parser is iterative and stops at the first offence, so hostile input costs no more than reading it."""
    loader = parser(text)
    try:
        depth = documents = 0
        while loader.check_event():
            event = loader.get_event()
            mark = event.start_mark
            if isinstance(event, yaml.AliasEvent):
                raise _Refused(f"YAML aliases are not allowed (alias *{_clip(event.anchor)} at line {_line(mark)})")
            if getattr(event, "anchor", None) is not None:
                raise _Refused(f"YAML aliases are not allowed (anchor &{_clip(event.anchor)} at line {_line(mark)})")
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise _Refused(f"is nested deeper than {MAX_DEPTH} levels "
                                   f"(at line {_line(mark)}, column {mark.column + 1})")
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
            elif isinstance(event, yaml.DocumentStartEvent):
                documents += 1
                if documents > 1:
                    raise _Refused(f"holds more than one YAML document (the second starts at line {_line(mark)})")
    finally:
        loader.dispose()


def _read_text(path: Path, source: str) -> str:
    try:
        mode = path.stat().st_mode
        if stat.S_ISDIR(mode):
            raise ConfigError(source, "", MISSING, "is a directory, not a file")
        if not stat.S_ISREG(mode):  # a FIFO or device would block or never end
            raise ConfigError(source, "", MISSING, "is not a regular file")
        with path.open("rb") as f:
            data = f.read(MAX_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(source, "", MISSING, "file not found") from None
    except OSError as exc:
        raise ConfigError(source, "", MISSING, f"cannot be read ({exc.strerror or exc})") from None
    if len(data) > MAX_BYTES:
        raise ConfigError(source, "", MISSING, f"is too large for a config file (over {MAX_BYTES} bytes)")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "", MISSING, f"is not a text file (byte 0x{data[exc.start]:02x} at offset "
                                               f"{exc.start} is not UTF-8)") from None
    # PyYAML's own message for these spans two lines and counts from 0; same character set as its reader.
    bad = Reader.NON_PRINTABLE.search(text)
    if bad:
        line = text.count("\n", 0, bad.start()) + 1
        column = bad.start() - (text.rfind("\n", 0, bad.start()) + 1) + 1
        raise ConfigError(source, "", MISSING, f"is not a text file (unprintable character U+{ord(bad.group()):04X} "
                                               f"at line {line}, column {column})")
    return text


def load_yaml(path: str | Path) -> Any:
    """The single YAML document in `path` as plain data (None for an empty file); any problem is a ConfigError."""
    source = str(path)
    text = _read_text(Path(path), source)
    try:
        try:
            _check_events(text, _Loader)
        except yaml.YAMLError as exc:
            # libyaml looks ahead up to 1024 characters, so `[[[[...` can reach its own cap of 1000 levels first.
            if getattr(exc, "problem", None) == "exceeded maximum nesting depth":
                raise _Refused(f"is nested deeper than {MAX_DEPTH} levels (at line {_line(exc.problem_mark)})")
            # libyaml's other messages are terser; the pure parser names the character it found, as read_yaml did.
            _check_events(text, yaml.SafeLoader)
            raise
        loader = _Loader(text)
        try:
            return loader.get_single_data()
        finally:
            loader.dispose()
    except _Refused as exc:
        raise ConfigError(source, "", MISSING, str(exc)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "somewhere"
        problem = getattr(exc, "problem", None) or " ".join(str(exc).split())
        problem = _clip(problem, 100)  # it may quote a tag or handle of any length from the file
        raise ConfigError(source, "", MISSING, f"is not valid YAML ({problem} at {where})") from None
