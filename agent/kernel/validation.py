"""YAML -> typed, frozen, validated config sections, with one line per mistake and every mistake at once.

A section is a frozen dataclass declared with `@section`: field types say what is expected, `spec(...)` adds ranges
and a description. `build` checks plain YAML data against the field types strictly (nothing is coerced: a string is
never read as a number, a number never as true or false; a whole number is a number), so a section also has a JSON
Schema (`schema_of`). Every error names the file, the key path, the value and what was expected, so a person can fix
a file in one go. Used for robot configs and world files alike.

The types a section may hold: bool, int, float, str, Literal, Optional, a union of those, tuple[X, ...] and
fixed-length tuples, another section, `choice_of(...)` (sections picked by their `driver` key), and Annotated[...]
with `spec` bounds. The checks are written here rather than taken from a validation library: pydantic's import
and schema building alone took 0.4 s of `gope config check`, which now takes about 0.1 s in all.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import operator
import types
import typing
from pathlib import Path
from typing import Any, Iterable, Mapping, NamedTuple

from agent.kernel.config_error import MISSING, ConfigError, shown
from agent.kernel.yaml_input import load_yaml

# The key that picks a section's class wherever sections are alternatives (a base's or a camera's `driver`).
TAG_KEY = "driver"
# A failed value: the problem is in the list already.
_BAD = object()
_SPEC = "gope.spec"


class Spec(NamedTuple):  # (a NamedTuple, as _Choice and _Field: building a dataclass costs `config check` a ms)
    """What `spec` adds to a field: numeric bounds and a short description."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    doc: str = ""


class _Choice(NamedTuple):
    """Marks a `choice_of` union: the member is picked by the value of `key`."""

    key: str


def section(cls: type | None = None, *, kw_only: bool = False):
    """Declares a frozen config section: `@section class X: ...` (or `@section(kw_only=True)`, for a section
    that extends another with keys that have no default).

    A section is a dataclass (`fields`, `replace`, `asdict` work) whose `__init__`, `__repr__`, `__eq__`,
    `__hash__` and frozen `__setattr__` are the shared ones below: the dataclass module writes and compiles six
    functions per class, which for the three dozen sections was half of `gope config check`'s time."""
    def wrap(c: type) -> type:
        if c.__doc__ is None:  # the dataclass module would write one from the shared `__init__`'s (*args, **kwargs)
            c.__doc__ = f"The {c.__name__} section of a config file: its keys are its fields."
        for name, method in _SECTION_METHODS.items():
            if name not in c.__dict__:
                setattr(c, name, method)
        c = dataclasses.dataclass(c, init=False, repr=False, eq=False, kw_only=kw_only)
        c.__section_init__ = _init_plan(c)
        return c
    return wrap(cls) if cls is not None else wrap


def _init_plan(cls: type) -> tuple[tuple[str, ...], tuple[dataclasses.Field, ...], tuple[dataclasses.Field, ...]]:
    """The names `__init__` takes by position, its fields, and the fields it sets from their defaults only."""
    fields = dataclasses.fields(cls)
    return (tuple(f.name for f in fields if f.init and not f.kw_only), tuple(f for f in fields if f.init),
            tuple(f for f in fields if not f.init))


def _has_default(f: dataclasses.Field) -> bool:
    return f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def _section_init(self, *args: Any, **kwargs: Any) -> None:
    positional, fields, others = type(self).__section_init__
    name = type(self).__qualname__
    if len(args) > len(positional):
        raise TypeError(f"{name}() takes {len(positional)} positional arguments but {len(args)} were given")
    given = dict(zip(positional, args))
    for key, value in kwargs.items():
        if key in given:
            raise TypeError(f"{name}() got multiple values for argument {key!r}")
        given[key] = value
    for f in fields:
        if f.name in given:
            object.__setattr__(self, f.name, given.pop(f.name))
        elif _has_default(f):
            object.__setattr__(self, f.name, _default(f))
        else:
            raise TypeError(f"{name}() missing required argument: {f.name!r}")
    if given:
        raise TypeError(f"{name}() got an unexpected keyword argument {next(iter(given))!r}")
    for f in others:
        if _has_default(f):
            object.__setattr__(self, f.name, _default(f))
    if hasattr(self, "__post_init__"):
        self.__post_init__()


def _section_repr(self) -> str:
    shown_fields = ", ".join(f"{f.name}={getattr(self, f.name)!r}" for f in dataclasses.fields(self) if f.repr)
    return f"{type(self).__qualname__}({shown_fields})"


def _compared(self) -> tuple[Any, ...]:
    return tuple(getattr(self, f.name) for f in dataclasses.fields(self) if f.compare)


def _section_eq(self, other: Any) -> Any:
    return _compared(self) == _compared(other) if other.__class__ is self.__class__ else NotImplemented


def _section_hash(self) -> int:
    return hash(_compared(self))


def _frozen(self, name: str, *_: Any) -> None:
    raise dataclasses.FrozenInstanceError(f"cannot assign to field {name!r}")


_SECTION_METHODS = {"__init__": _section_init, "__repr__": _section_repr, "__eq__": _section_eq,
                    "__hash__": _section_hash, "__setattr__": _frozen, "__delattr__": _frozen}


def spec(default: Any = dataclasses.MISSING, *, ge: float | None = None, gt: float | None = None,
         le: float | None = None, lt: float | None = None, doc: str = "") -> Any:
    """A section field with numeric bounds (ge/gt/le/lt) and a short description; also the bounds of a list's
    items, as `Annotated[float, spec(ge=0)]`."""
    if isinstance(default, (list, dict, set)):
        raise TypeError("use a tuple or a section as a default")
    return dataclasses.field(default=default, metadata={_SPEC: Spec(ge, gt, le, lt, doc)})


def choice_of(*classes: type) -> Any:
    """The type of a key whose `driver` picks one of `classes` (each declares `driver` as a Literal): a key that
    belongs to another choice is then an unknown key."""
    return typing.Annotated[typing.Union[classes], _Choice(TAG_KEY)]


def invalid(key: str, value: Any, expected: str) -> ConfigError:
    """The error a section's `__post_init__` raises for a check across its keys: `key` is relative to the section
    ("" for the section itself, `signs[2].facade` from the top of a world), `value` the value there or MISSING.
    `build` names the file and the whole key path, and the message cuts the value as it cuts every other."""
    return ConfigError("", key, value, expected)


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file with the hardened safe loader; every problem with the file becomes a ConfigError."""
    return load_yaml(path)


def required_keys(cls: Any) -> frozenset[str]:
    """The keys of section `cls` that have no default."""
    return frozenset(name for name, f in _fields(cls).items() if f.required)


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
    if not problems:
        out = _Check(source, problems).value(cls, data, "")
        if not problems:
            return out
    raise ConfigError.of(problems)


# --- the fields of a section ----------------------------------------------------------------------------------

class _Field(NamedTuple):
    type: Any
    spec: Spec | None
    required: bool
    default: Any


@functools.lru_cache(maxsize=None)
def _fields(cls: type) -> dict[str, _Field]:
    """The keys of section `cls` (its init fields) with their evaluated types; cached, as evaluating the string
    annotations compiles each one."""
    hints = typing.get_type_hints(cls, include_extras=True)
    return {f.name: _Field(hints[f.name], f.metadata.get(_SPEC), not _has_default(f), f.default)
            for f in dataclasses.fields(cls) if f.init}


def _unwrap(tp: Any) -> tuple[Any, tuple[Spec, ...], _Choice | None]:
    """The type behind Annotated, with the bounds and the choice marker it carried."""
    specs: tuple[Spec, ...] = ()
    choice = None
    while typing.get_origin(tp) is typing.Annotated:
        tp, *extras = typing.get_args(tp)
        for e in extras:
            if isinstance(e, _Choice):
                choice = e
            elif isinstance(e, dataclasses.Field) and _SPEC in e.metadata:
                specs += (e.metadata[_SPEC],)
    return tp, specs, choice


def _members(tp: Any) -> tuple[Any, ...] | None:
    """The members of a union type, or None for any other type."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return typing.get_args(tp)
    return None


def _choices(union: Any) -> dict[Any, type]:
    """Tag value -> the section class of a `choice_of` union that declares it."""
    return {tag: cls for cls in _members(union) or () for tag in typing.get_args(_fields(cls)[TAG_KEY].type)}


# --- checking plain data --------------------------------------------------------------------------------------

class _Check:
    """One pass over a file's data: the checked value of each key, every problem appended to `problems`."""

    def __init__(self, source: str, problems: list[ConfigError]) -> None:
        self.source, self.problems = source, problems

    def fail(self, key: str, value: Any, expected: str) -> Any:
        self.problems.append(ConfigError(self.source, key, value, expected))
        return _BAD

    def value(self, tp: Any, value: Any, key: str, specs: tuple[Spec, ...] = ()) -> Any:
        tp, more, choice = _unwrap(tp)
        specs += more
        if choice is not None:
            return self.choice(tp, value, key)
        members = _members(tp)
        if members is not None:
            return self.union(members, value, key, specs)
        origin = typing.get_origin(tp)
        if origin is typing.Literal:
            return self.literal(typing.get_args(tp), value, key)
        if origin is tuple:
            return self.items(typing.get_args(tp), value, key)
        if dataclasses.is_dataclass(tp):
            return self.section(tp, value, key)
        if tp is bool:
            return value if isinstance(value, bool) else self.fail(key, value, "expected true or false")
        if tp is str:
            if not isinstance(value, str):
                return self.fail(key, value, "expected a string")
            return value if value else self.fail(key, value, "expected a non-empty string")
        if tp in (int, float):
            return self.number(tp, value, key, specs)
        raise TypeError(f"a config section cannot hold a {tp!r} ({key})")

    def number(self, tp: type, value: Any, key: str, specs: tuple[Spec, ...]) -> Any:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (tp is int and isinstance(value, float)):
            return self.fail(key, value, f"expected {_TYPE_WORDS[tp]}")
        if isinstance(value, float) and not math.isfinite(value):
            return self.fail(key, value, "expected a finite number")
        for s in specs:  # compared as they are: a whole number of any length against a bound is exact
            for bound, sign, outside in ((s.ge, "≥", operator.lt), (s.gt, ">", operator.le),
                                         (s.le, "≤", operator.gt), (s.lt, "<", operator.ge)):
                if bound is not None and outside(value, bound):
                    return self.fail(key, value, f"out of range: expected a value {sign} {bound:g}")
        if tp is float and isinstance(value, int):
            try:
                return float(value)
            except OverflowError:
                return self.fail(key, value, "out of range: beyond what a number holds (about ±1.8e308)")
        return value

    def literal(self, choices: tuple[Any, ...], value: Any, key: str) -> Any:
        # strict: true is not 1, nor 1.0 a whole number
        if any(type(value) is type(c) and value == c for c in choices):
            return value
        hint = _did_you_mean(value, [str(c) for c in choices]).replace("; did", " (did").replace("?", "?)")
        return self.fail(key, value, f"expected one of {_one_of(choices, hint)}")

    def union(self, members: tuple[Any, ...], value: Any, key: str, specs: tuple[Spec, ...]) -> Any:
        if value is None and type(None) in members:
            return None
        others = [m for m in members if m is not type(None)]
        if len(others) == 1:
            return self.value(others[0], value, key, specs)
        for member in others:
            trial = _Check(self.source, [])
            out = trial.value(member, value, key, specs)
            if not trial.problems:
                return out
        return self.fail(key, value, "expected " + " or ".join(_type_word(m) for m in others))

    def items(self, args: tuple[Any, ...], value: Any, key: str) -> Any:
        if not isinstance(value, (list, tuple)):
            return self.fail(key, value, "expected a list")
        variadic = len(args) == 2 and args[1] is Ellipsis
        types_ = [args[0]] * len(value) if variadic else args
        before = len(self.problems)
        out = tuple(self.value(tp, v, _join(key, i), ()) for i, (tp, v) in enumerate(zip(types_, value)))
        if not variadic and len(value) != len(args):
            self.fail(key, value, f"expected {len(args)} items, got {len(value)}")
        return out if len(self.problems) == before else _BAD

    def section(self, cls: type, value: Any, key: str, chosen: Any = None) -> Any:
        if isinstance(value, cls):
            return value
        if not isinstance(value, dict):
            return self.fail(key, value, "expected a mapping")
        fields = _fields(cls)
        before = len(self.problems)
        given = {}
        for name, f in fields.items():
            if name in value:
                given[name] = self.value(f.type, value[name], _join(key, name), (f.spec,) if f.spec else ())
            elif f.required:
                self.fail(_join(key, name), MISSING, "missing key")
        names = list(fields)
        what = f"not a key of the {chosen} {TAG_KEY}" if chosen is not None else "unknown key"
        for name in value:
            if name not in fields:
                self.fail(_join(key, name), value[name],
                          what + _did_you_mean(name, names, f"; valid keys: {_listing(names)}"))
        if len(self.problems) > before:
            return _BAD
        try:
            return cls(**given)
        except ConfigError as cause:  # raised with `invalid`: the key is relative to the section
            return self.fail(_within(key, cause.key) or "(top level)", cause.value, cause.expected)
        except ValueError as cause:
            return self.fail(key or "(top level)", MISSING, str(cause))

    def choice(self, union: Any, value: Any, key: str) -> Any:
        if not isinstance(value, dict):
            return self.fail(key, value, "expected a mapping")
        choices = _choices(union)
        tag_key = _join(key, TAG_KEY)
        if TAG_KEY not in value:
            return self.fail(tag_key, MISSING, f"missing key: expected one of {_one_of(list(choices), '')}")
        tag = value[TAG_KEY]
        cls = next((c for t, c in choices.items() if type(t) is type(tag) and t == tag), None)
        if cls is None:
            hint = _did_you_mean(tag, [str(c) for c in choices]).replace("; did", " (did").replace("?", "?)")
            return self.fail(tag_key, tag, f"expected one of {_one_of(list(choices), hint)}")
        return self.section(cls, value, key, chosen=tag)


def _plain_problems(value: Any, source: str, key: str) -> list[ConfigError]:
    """What YAML reads but a config has no use for (non-string keys, dates, binary), named before the checks
    would misread it."""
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
    """Whether `data` holds only what a config may (the quick answer for a good file, which `_plain_problems`
    would spend most of a world's time on)."""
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


_TYPE_WORDS = {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}


def _type_word(tp: Any) -> str:
    tp = _unwrap(tp)[0]
    if tp in _TYPE_WORDS:
        return _TYPE_WORDS[tp]
    return "a mapping" if dataclasses.is_dataclass(tp) else "a list" if typing.get_origin(tp) is tuple else str(tp)


def _listing(items: list[str], budget: int = 110) -> str:
    """`a, b, c`, cut to about `budget` characters with a count of the rest, so that a line stays short."""
    for i in range(1, len(items)):
        if len(", ".join(items[:i + 1])) > budget:
            return f"{', '.join(items[:i])}, … ({len(items) - i} more)"
    return ", ".join(items)


def _one_of(choices: Iterable[Any], hint: str) -> str:
    """The choices and the hint after them, the list shortened first: the hint is what a person needs."""
    return _listing([repr(c) for c in choices], budget=110 - len(hint)) + hint


def _did_you_mean(word: Any, options: list[str], fallback: str = "") -> str:
    import difflib  # only a file with a mistake needs it
    near = difflib.get_close_matches(str(word), options, n=1)
    return f"; did you mean {near[0]!r}?" if near else fallback


# --- the JSON Schema ------------------------------------------------------------------------------------------

def schema_of(cls: Any) -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of section `cls`, for editors (`gope config schema`) and as the fuzz
    test's oracle: nested sections are `$defs`."""
    defs: dict[str, Any] = {}
    top = _section_schema(cls, defs)
    return {**top, "$defs": dict(sorted(defs.items()))} if defs else top


def _section_schema(cls: type, defs: dict[str, Any]) -> dict[str, Any]:
    props = {}
    for name, f in _fields(cls).items():
        prop = _schema(f.type, defs, (f.spec,) if f.spec else ())
        if f.spec and f.spec.doc:
            prop["description"] = f.spec.doc
        if not f.required and f.default is not dataclasses.MISSING and _is_json(f.default):
            prop["default"] = list(f.default) if isinstance(f.default, tuple) else f.default
        props[name] = prop
    out: dict[str, Any] = {"title": cls.__name__, "type": "object", "properties": props,
                           "required": [n for n, f in _fields(cls).items() if f.required],
                           "additionalProperties": False}
    if cls.__doc__ and not cls.__doc__.startswith(cls.__name__ + "("):  # not the dataclass's generated one
        out["description"] = " ".join(cls.__doc__.split())
    return out


def _ref(cls: type, defs: dict[str, Any]) -> dict[str, Any]:
    name = cls.__name__
    if name not in defs:
        defs[name] = {}  # a placeholder first: a section may be reached again while it is described
        defs[name] = _section_schema(cls, defs)
    return {"$ref": f"#/$defs/{name}"}


def _schema(tp: Any, defs: dict[str, Any], specs: tuple[Spec, ...]) -> dict[str, Any]:
    tp, more, choice = _unwrap(tp)
    specs += more
    if choice is not None:
        choices = _choices(tp)
        return {"oneOf": [_ref(c, defs) for c in choices.values()],
                "discriminator": {"propertyName": choice.key,
                                  "mapping": {str(t): f"#/$defs/{c.__name__}" for t, c in choices.items()}}}
    members = _members(tp)
    if members is not None:
        return {"anyOf": [_schema(m, defs, specs) for m in members]}
    origin = typing.get_origin(tp)
    if origin is typing.Literal:
        choices = list(typing.get_args(tp))
        return {"type": _JSON_TYPES[type(choices[0])], "enum": choices}
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _schema(args[0], defs, ())}
        return {"type": "array", "prefixItems": [_schema(a, defs, ()) for a in args],
                "minItems": len(args), "maxItems": len(args)}
    if dataclasses.is_dataclass(tp):
        return _ref(tp, defs)
    if tp is type(None):
        return {"type": "null"}
    out: dict[str, Any] = {"type": _JSON_TYPES[tp]}
    if tp is str:
        out["minLength"] = 1
    for s in specs:
        for name, bound in (("minimum", s.ge), ("exclusiveMinimum", s.gt), ("maximum", s.le),
                            ("exclusiveMaximum", s.lt)):
            if bound is not None and tp in (int, float):
                out[name] = bound
        if s.doc and "description" not in out:
            out["description"] = s.doc
    return out


_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string", type(None): "null"}


def _is_json(value: Any) -> bool:
    if isinstance(value, tuple):
        return all(_is_json(v) for v in value)
    return isinstance(value, _PLAIN)
