"""YAML -> typed, frozen dataclasses, with one clear message per mistake.

The schema is the dataclass itself: field types say what is expected, `spec(...)` metadata adds ranges and units.
Every error names the file, the key path, the value and what was expected, so a person can fix it in one go.
Used for robot configs and world files alike.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal

import yaml


class ConfigError(ValueError):
    """Bad input in a config or world file. `str()` is the whole message for a person."""

    def __init__(self, source: str, key: str, value: Any, expected: str) -> None:
        self.source, self.key, self.value, self.expected = source, key, value, expected
        where = f"{source}: {key}" if key else source
        shown = "" if value is MISSING else f" = {value!r}"
        super().__init__(f"{where}{shown}: {expected}")


class _Missing:
    """Marks a key that is absent (as opposed to present with the value None)."""

    def __repr__(self) -> str:
        return "<missing>"


MISSING = _Missing()


@dataclasses.dataclass(frozen=True)
class Tagged:
    """`Annotated[A | B | C, Tagged("driver")]`: a mapping whose `driver` value picks which dataclass it is, so a
    key that belongs to another choice is an unknown key. Each choice declares the tag as a `Literal` field."""

    key: str


def spec(default: Any = dataclasses.MISSING, *, ge: float | None = None, gt: float | None = None,
         le: float | None = None, lt: float | None = None, doc: str = "") -> Any:
    """A dataclass field with numeric bounds checked on load (ge/gt/le/lt) and a short description."""
    meta = {"ge": ge, "gt": gt, "le": le, "lt": lt, "doc": doc}
    if isinstance(default, (list, dict, set)):
        raise TypeError("use a tuple or a frozen dataclass as a default")
    return dataclasses.field(default=default, metadata=meta)


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file with `safe_load`; missing file and syntax errors become ConfigError."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(str(path), "", MISSING, "file not found") from None
    except OSError as exc:
        raise ConfigError(str(path), "", MISSING, f"cannot be read ({exc.strerror})") from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else "somewhere"
        problem = getattr(exc, "problem", None) or str(exc)
        raise ConfigError(str(path), "", MISSING, f"is not valid YAML ({problem} at {where})") from None


def build(cls: type, data: Any, source: str, key: str = "") -> Any:
    """Turn plain YAML data into an instance of dataclass `cls`, validating as it goes."""
    return _convert(cls, data, source, key)


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _describe(typing.get_args(tp)[0])
    if tp is float:
        return "a number"
    if tp is int:
        return "a whole number"
    if tp is bool:
        return "true or false"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(_describe(a) for a in args) + " (or null)"
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_describe(args[0])}s"
        return f"a list of {len(args)} items ({', '.join(_describe(a) for a in args)})"
    if dataclasses.is_dataclass(tp):
        return f"a mapping with keys {', '.join(f.name for f in dataclasses.fields(tp))}"
    return getattr(tp, "__name__", str(tp))


def _join(key: str, name: str | int) -> str:
    if isinstance(name, int):
        return f"{key}[{name}]"
    return f"{key}.{name}" if key else name


def _convert(tp: Any, value: Any, source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        inner, *extras = typing.get_args(tp)
        tag = next((e for e in extras if isinstance(e, Tagged)), None)
        return _convert_tagged(inner, tag.key, value, source, key) if tag else _convert(inner, value, source, key)
    if dataclasses.is_dataclass(tp):
        return _convert_dataclass(tp, value, source, key)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _convert(arg, value, source, key)
            except ConfigError as exc:
                errors.append(exc)
        if len(errors) == 1:
            raise errors[0]
        raise ConfigError(source, key, value, f"expected {_describe(tp)}")
    if origin is Literal:
        choices = typing.get_args(tp)
        if value in choices:
            return value
        near = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ConfigError(source, key, value, f"expected {_describe(tp)}{hint}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, value, f"expected {_describe(tp)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, source, _join(key, i)) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(source, key, value, f"expected {_describe(tp)}, got {len(value)} items")
        return tuple(_convert(a, v, source, _join(key, i)) for i, (a, v) in enumerate(zip(args, value)))
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(source, key, value, "expected true or false")
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(source, key, value, "expected a whole number")
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(source, key, value, "expected a finite number")
            return float(value)
        raise ConfigError(source, key, value, "expected a number")
    if tp is str:
        if isinstance(value, str) and value.strip():
            return value
        raise ConfigError(source, key, value, "expected a non-empty string")
    raise TypeError(f"unsupported schema type {tp!r} at {key}")  # a bug in a schema, not in the user's file


def _check_bounds(field: dataclasses.Field, value: Any, source: str, key: str) -> None:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return
    m = field.metadata
    checks = [("ge", lambda b: value >= b, "≥"), ("gt", lambda b: value > b, ">"),
              ("le", lambda b: value <= b, "≤"), ("lt", lambda b: value < b, "<")]
    for name, ok, sign in checks:
        bound = m.get(name)
        if bound is not None and not ok(bound):
            bounds = [f"{s} {m[n]:g}" for n, _, s in checks if m.get(n) is not None]
            raise ConfigError(source, key, value, f"out of range: expected a value {' and '.join(bounds)}")


def _tag_choices(union: Any, tag: str) -> dict[Any, type]:
    """Tag value -> the dataclass of a tagged union that declares it."""
    return {choice: cls for cls in typing.get_args(union)
            for choice in typing.get_args(typing.get_type_hints(cls)[tag])}


def _convert_tagged(union: Any, tag: str, value: Any, source: str, key: str) -> Any:
    choices = _tag_choices(union, tag)
    described = "one of " + ", ".join(repr(c) for c in choices)
    if not isinstance(value, dict):
        raise ConfigError(source, key, value, f"expected a mapping with the key {tag!r} ({described})")
    if tag not in value:
        raise ConfigError(source, _join(key, tag), MISSING, f"missing key: expected {described}")
    chosen = value[tag]
    if not isinstance(chosen, (str, int)) or isinstance(chosen, bool) or chosen not in choices:
        near = difflib.get_close_matches(str(chosen), [str(c) for c in choices], n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ConfigError(source, _join(key, tag), chosen, f"expected {described}{hint}")
    return _convert_dataclass(choices[chosen], value, source, key, owner=f"the {chosen} {tag}")


def _convert_dataclass(cls: type, value: Any, source: str, key: str, owner: str = "") -> Any:
    if not isinstance(value, dict):
        raise ConfigError(source, key, value, f"expected {_describe(cls)}")
    hints = typing.get_type_hints(cls, include_extras=True)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    for name in value:
        if name not in fields:
            near = difflib.get_close_matches(str(name), list(fields), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f"; valid keys: {', '.join(fields)}"
            what = f"not a key of {owner}" if owner else "unknown key"
            raise ConfigError(source, _join(key, str(name)), value[name], f"{what}{hint}")
    kwargs = {}
    for name, field in fields.items():
        sub = _join(key, name)
        if name not in value:
            if field.default is dataclasses.MISSING and field.default_factory is dataclasses.MISSING:
                raise ConfigError(source, sub, MISSING, f"missing key: expected {_describe(hints[name])}")
            continue
        converted = _convert(hints[name], value[name], source, sub)
        _check_bounds(field, converted, source, sub)
        kwargs[name] = converted
    try:
        obj = cls(**kwargs)
    except ConfigError:
        raise
    except ValueError as exc:  # cross-field checks in __post_init__
        raise ConfigError(source, key or "(top level)", MISSING, str(exc)) from None
    return obj
