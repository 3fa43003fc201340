"""YAML -> typed, frozen, validated config sections, with one line per mistake and every mistake at once.

A section is a dataclass declared with `@section`: field types say what is expected, `spec(...)` adds ranges and a
description. Validation is pydantic's (strict: nothing is coerced, a string is never read as a number), so a section
also has a JSON Schema (`schema_of`). Every error names the file, the key path, the value and what was expected, so
a person can fix a file in one go. Used for robot configs and world files alike.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import json
import types
import typing
from pathlib import Path
from typing import Any, Iterable, Mapping

import pydantic
import pydantic.dataclasses

from agent.kernel.config_error import MISSING, ConfigError, shown
from agent.kernel.yaml_input import load_yaml

# The key that picks a section's class wherever sections are alternatives (a base's or a camera's `driver`).
TAG_KEY = "driver"

_SECTION = pydantic.ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, str_min_length=1,
                               revalidate_instances="never")


def section(cls: type | None = None, *, kw_only: bool = False):
    """Declares a frozen config section: `@section class X: ...` (or `@section(kw_only=True)`, for a section
    that extends another with keys that have no default)."""
    def wrap(c: type) -> type:
        return pydantic.dataclasses.dataclass(c, frozen=True, kw_only=kw_only, config=_SECTION)
    return wrap(cls) if cls is not None else wrap


def spec(default: Any = dataclasses.MISSING, *, ge: float | None = None, gt: float | None = None,
         le: float | None = None, lt: float | None = None, doc: str = "") -> Any:
    """A section field with numeric bounds (ge/gt/le/lt) and a short description."""
    if isinstance(default, (list, dict, set)):
        raise TypeError("use a tuple or a section as a default")
    value = pydantic.fields.PydanticUndefined if default is dataclasses.MISSING else default
    return pydantic.Field(value, ge=ge, gt=gt, le=le, lt=lt, description=doc or None)


def choice_of(*classes: type) -> Any:
    """The type of a key whose `driver` picks one of `classes` (each declares `driver` as a Literal): a key that
    belongs to another choice is then an unknown key."""
    return typing.Annotated[typing.Union[classes], pydantic.Field(discriminator=TAG_KEY)]


def invalid(key: str, value: Any, expected: str) -> ConfigError:
    """The error a section's `__post_init__` raises for a check across its keys: `key` is relative to the section
    ("" for the section itself, `signs[2].facade` from the top of a world), `value` the value there or MISSING.
    `build` names the file and the whole key path, and the message cuts the value as it cuts every other."""
    return ConfigError("", key, value, expected)


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file with the hardened safe loader; every problem with the file becomes a ConfigError."""
    return load_yaml(path)


@functools.lru_cache(maxsize=None)
def _adapter(cls: Any) -> pydantic.TypeAdapter:
    return pydantic.TypeAdapter(cls)


def schema_of(cls: Any) -> dict[str, Any]:
    """The JSON Schema of a section (for editors: `gope config schema`)."""
    return _adapter(cls).json_schema()


def required_keys(cls: Any) -> frozenset[str]:
    """The keys of section `cls` that have no default."""
    return frozenset(f.name for f in dataclasses.fields(cls)
                     if f.init and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING)


def check_kind(data: Any, source: str, cls: Any, kind: str, others: Mapping[str, Iterable[str]]) -> None:
    """Refuse, in one line, a file of another kind given where `kind` (section `cls`) is expected: one that has
    every key of `others[name]` (the keys each such file must have) and none of the keys `cls` requires besides
    those, e.g. a world file passed to `gope config check`. Anything else is left to `build` to point out."""
    if not isinstance(data, dict):
        return
    for name, keys in others.items():
        theirs = set(keys)
        if theirs <= data.keys() and not (required_keys(cls) - theirs) & data.keys():
            raise ConfigError(source, "", MISSING, f"this is {name}, not {kind}")


def build(cls: Any, data: Any, source: str) -> Any:
    """Turn plain YAML data into an instance of section `cls`; raises one ConfigError listing every problem."""
    problems = [] if _is_plain(data) else _plain_problems(data, source, "")
    if problems:
        raise ConfigError.of(problems)
    try:
        # JSON mode: strict typing that still reads YAML lists as tuples and mappings as sections.
        return _adapter(cls).validate_json(json.dumps(data))
    except pydantic.ValidationError as exc:
        raise ConfigError.of([_problem(cls, data, source, e) for e in exc.errors()]) from None


def _plain_problems(value: Any, source: str, key: str) -> list[ConfigError]:
    """What JSON cannot carry (non-string keys, dates, binary), named before validation would misread it."""
    if isinstance(value, dict):
        out = []
        for k, v in value.items():
            if not isinstance(k, str):
                out.append(ConfigError(source, _join(key, str(k)), MISSING, f"a key must be a name, not {shown(k)}"))
            else:
                out.extend(_plain_problems(v, source, _join(key, k)))
        return out
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in _plain_problems(v, source, _join(key, i))]
    if isinstance(value, _PLAIN):
        return []
    return [ConfigError(source, key, value, f"expected a number, a string, a list or a mapping, "
                                            f"not a {type(value).__name__}")]


_PLAIN = (str, int, float, bool, type(None))


def _is_plain(data: Any) -> bool:
    """Whether JSON carries `data` as it is: the quick answer for a good file, which `_plain_problems` would spend
    most of a world's validation time on."""
    stack = [data]
    while stack:
        value = stack.pop()
        if isinstance(value, dict):
            if not all(isinstance(k, str) for k in value):
                return False
            stack.extend(value.values())
        elif isinstance(value, list):
            stack.extend(value)
        elif not isinstance(value, _PLAIN):
            return False
    return True


def _within(key: str, inner: str) -> str:
    """Key path `inner`, relative to the section at `key`, from the top of the file."""
    return key + inner if not key or not inner or inner.startswith("[") else f"{key}.{inner}"


def _join(key: str, name: str | int) -> str:
    if isinstance(name, int):
        return f"{key}[{name}]"
    return f"{key}.{name}" if key else name


def _walk(cls: Any, data: Any, loc: tuple, missing_key: bool) -> tuple[str, Any, Any]:
    """The key path of a pydantic error location in the user's terms, the value there, and the section class
    that holds the last key. pydantic adds the chosen tag and union member names to locations: those are not
    keys of the file and are skipped."""
    key, node, owner = "", data, cls
    for i, part in enumerate(loc):
        last = i == len(loc) - 1
        if isinstance(node, dict) and node.get(TAG_KEY) == part and _is_union(owner):
            owner = _tagged_choice(owner, part)
        elif isinstance(node, dict) and (part in node or (last and missing_key)):
            owner = _field_type(owner, part, node)
            key, node = _join(key, part), node.get(part, MISSING)
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            owner = _item_type(owner)
            key, node = _join(key, part), node[part]
    return key, node, owner


def _is_union(tp: Any) -> bool:
    return typing.get_origin(_strip(tp)) in (typing.Union, types.UnionType)


def _strip(tp: Any) -> Any:
    """The section class behind Annotated / Optional wrappers, or the type itself."""
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(members) == 1:
            return _strip(members[0])
    return tp


def _field_type(owner: Any, name: Any, node: dict) -> Any:
    owner = _strip(owner)
    if typing.get_origin(owner) in (typing.Union, types.UnionType) and TAG_KEY in node:
        owner = _tagged_choice(owner, node[TAG_KEY])
    if dataclasses.is_dataclass(owner):
        return _hints(owner).get(name)
    return None


@functools.lru_cache(maxsize=None)
def _hints(cls: type) -> dict[str, Any]:
    """The evaluated field types of a section (evaluating the string annotations compiles each one: slow)."""
    return typing.get_type_hints(cls, include_extras=True)


def _item_type(owner: Any) -> Any:
    args = typing.get_args(_strip(owner))
    return args[0] if args else None


def _tag_choices(union: Any) -> dict[Any, type]:
    """Tag value -> the section class of a `choice_of` union that declares it."""
    return {tag: cls for cls in typing.get_args(_strip(union)) if dataclasses.is_dataclass(cls)
            for tag in typing.get_args(_hints(cls).get(TAG_KEY, None))}


def _tagged_choice(union: Any, tag: Any) -> Any:
    return _tag_choices(union).get(tag, union)


def _listing(items: list[str], budget: int = 110) -> str:
    """`a, b, c`, cut to about `budget` characters with a count of the rest, so that a line stays short."""
    for i in range(1, len(items)):
        if len(", ".join(items[:i + 1])) > budget:
            return f"{', '.join(items[:i])}, … ({len(items) - i} more)"
    return ", ".join(items)


def _one_of(choices: Any, hint: str) -> str:
    """The choices and the hint after them, the list shortened first: the hint is what a person needs."""
    return _listing([repr(c) for c in choices], budget=110 - len(hint)) + hint


def _did_you_mean(word: Any, options: list[str], fallback: str = "") -> str:
    near = difflib.get_close_matches(str(word), options, n=1)
    return f"; did you mean {near[0]!r}?" if near else fallback


def _bound(cls: Any, data: Any, loc: tuple, side: str) -> str | None:
    """The upper ("le") or lower ("ge") bound of the number at `loc`, as `≤ 1000` or `< 1`; None when unbounded.
    Bounds are on the section's field (`spec`) or on the type of a list item (`Annotated[float, spec(...)]`)."""
    _, _, parent = _walk(cls, data, loc[:-1], missing_key=False)
    _, _, owner = _walk(cls, data, loc, missing_key=False)
    parent, constraints = _strip(parent), []
    fields = getattr(parent, "__pydantic_fields__", {}) if dataclasses.is_dataclass(parent) else {}
    if loc and loc[-1] in fields:
        constraints += fields[loc[-1]].metadata
    while typing.get_origin(owner) is typing.Annotated:
        extras = typing.get_args(owner)[1:]
        constraints += [m for e in extras for m in (e.metadata if isinstance(e, pydantic.fields.FieldInfo) else [e])]
        owner = typing.get_args(owner)[0]
    signs = {"le": "≤", "lt": "<"} if side == "le" else {"ge": "≥", "gt": ">"}
    for c in constraints:
        for name, sign in signs.items():
            if getattr(c, name, None) is not None:
                return f"{sign} {getattr(c, name):g}"
    return None


_TYPE_WORDS = {"float_type": "a number", "float_parsing": "a number", "int_type": "a whole number",
               "int_from_float": "a whole number", "int_parsing": "a whole number", "bool_type": "true or false",
               "string_type": "a string", "tuple_type": "a list", "list_type": "a list",
               "dataclass_type": "a mapping", "dict_type": "a mapping", "model_type": "a mapping"}
_BOUND_SIGNS = {"greater_than": ">", "greater_than_equal": "≥", "less_than": "<", "less_than_equal": "≤"}


def _problem(cls: Any, data: Any, source: str, error: dict[str, Any]) -> ConfigError:
    kind, ctx, loc = error["type"], error.get("ctx") or {}, tuple(error["loc"])
    key, value, owner = _walk(cls, data, loc, missing_key=kind == "missing")
    if kind == "int_parsing_size" and typing.get_origin(_strip(owner)) is typing.Literal:
        kind = "literal_error"  # a whole number too long to read, where only a few numbers will do
    if kind == "missing" and isinstance(value, list):  # a fixed-length list one item short
        return ConfigError(source, key, value, f"expected {len(typing.get_args(_strip(owner)))} items, "
                                               f"got {len(value)} items")
    if kind == "missing":
        return ConfigError(source, key, MISSING, "missing key")
    if kind in ("unexpected_keyword_argument", "extra_forbidden"):
        _, parent, parent_type = _walk(cls, data, loc[:-1], missing_key=False)
        parent_type = _strip(parent_type)
        names = [f.name for f in dataclasses.fields(parent_type) if f.init] if dataclasses.is_dataclass(parent_type) else []
        chosen = parent.get(TAG_KEY) if isinstance(parent, dict) and loc[-2:-1] == (parent.get(TAG_KEY),) else None
        what = f"not a key of the {chosen} {TAG_KEY}" if chosen is not None else "unknown key"
        return ConfigError(source, key, value, what + _did_you_mean(loc[-1], names, f"; valid keys: {_listing(names)}"))
    if kind in ("union_tag_invalid", "union_tag_not_found"):
        choices = [str(c) for c in _tag_choices(owner)]
        tag_key = _join(key, TAG_KEY)
        if kind == "union_tag_not_found":
            return ConfigError(source, tag_key, MISSING, f"missing key: expected one of {_one_of(choices, '')}")
        hint = _did_you_mean(ctx.get("tag"), choices).replace("; did", " (did").replace("?", "?)")
        return ConfigError(source, tag_key, value.get(TAG_KEY) if isinstance(value, dict) else value,
                           f"expected one of {_one_of(choices, hint)}")
    if kind == "literal_error":
        choices = typing.get_args(_strip(owner))
        hint = _did_you_mean(value, [str(c) for c in choices]).replace("; did", " (did").replace("?", "?)")
        return ConfigError(source, key, value, f"expected one of {_one_of(choices, hint)}")
    if kind in _BOUND_SIGNS:
        bound = next(iter(ctx.values()))
        return ConfigError(source, key, value, f"out of range: expected a value {_BOUND_SIGNS[kind]} {bound:g}")
    if kind in ("finite_number", "int_parsing_size") and isinstance(value, int):  # too large for a float / to read
        bound = _bound(cls, data, loc, "le" if value > 0 else "ge")
        return ConfigError(source, key, value, "out of range: " + ("beyond what a number holds (about ±1.8e308)"
                                                                   if bound is None else f"expected a value {bound}"))
    if kind == "finite_number":
        return ConfigError(source, key, value, "expected a finite number")
    if kind in ("too_short", "too_long"):
        if kind == "too_short" and isinstance(value, str):
            return ConfigError(source, key, value, "expected a non-empty string")
        return ConfigError(source, key, value, f"expected {ctx.get('min_length', ctx.get('max_length'))} items, "
                                               f"got {ctx.get('actual_length')}")
    if kind == "string_too_short":
        return ConfigError(source, key, value, "expected a non-empty string")
    if kind == "value_error":
        cause = ctx.get("error")
        if isinstance(cause, ConfigError):  # raised with `invalid`: the key is relative to the section
            return ConfigError(source, _within(key, cause.key) or "(top level)", cause.value, cause.expected)
        return ConfigError(source, key or "(top level)", MISSING, str(cause or error["msg"]))
    if kind in _TYPE_WORDS:
        return ConfigError(source, key, value, f"expected {_TYPE_WORDS[kind]}")
    return ConfigError(source, key, value, error["msg"])

