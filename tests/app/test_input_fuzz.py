"""Fuzzing our own input files: every shipped robot config and world, mutated one key path at a time, either loads
or is refused with one short line per problem naming the file and the key; never a traceback, a hang, or success
for a file its own JSON Schema refuses.

The oracle is the published JSON Schema (`gope config schema` for robot configs, `schema_of(World)` for worlds),
checked here by a small validator of our own: a mutation the schema refuses must be refused. A mutation the schema
allows may still be refused by a check across keys (a sign off its facade, a start node outside the walkable area,
only some of a camera's fx, fy, cx, cy), and must then name a key of the file. What the schema allows is:
- deleting a key that has a default;
- null where a key is optional (`fx`, `color_bgr`, `max_drive_m`); a string, even a 500-character one, where any
  string will do (names, texts, ports, paths);
- a number inside the key's range: 0 or a negative number where the range allows it, and 1e300 only where a
  robot config key has no upper bound (every number of a world file has one, see
  `test_every_number_of_a_world_is_bounded`); 10**400 is a float's infinity, and refused as out of range;
- an unknown key nowhere, and a YAML duplicate key, alias, over-deep nesting or binary byte nowhere.
The default run mutates every key of the robot configs but, of a list of more than four items (a world's facades,
signs and occluders), only the keys of a seeded item, and tries the text mutations at 20 seeded key paths of each
file; `-m slow` mutates every key of every item.
"""

from __future__ import annotations

import functools
import itertools
import json
import math
import os
import pickle
import random
import re
import signal
import subprocess
import sys
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest
import yaml

from agent.app.robot_config import (DEFAULT_ROBOT_CONFIG, ROBOT_CONFIG_DIR, WORLD_DIR, RobotConfigFile,
                                    load_robot_config, robot_config_schema)
from agent.kernel.config_error import MISSING, ConfigError
from agent.kernel.validation import check_kind, required_keys, schema_of
from agent.kernel.yaml_input import MAX_DEPTH, load_yaml
from configs import ROBOT_CONFIG_KEYS, WORLD_FILE_KEYS
from mocks.world import World, load_world, world_from_data

REPO = Path(__file__).resolve().parents[2]
ROBOTS = sorted(ROBOT_CONFIG_DIR.glob("*.yaml"))
WORLDS = sorted(WORLD_DIR.glob("*.yaml"))
MAX_LINE_CHARS = 300
IN_PROCESS_TIMEOUT_S = 5.0  # one load takes milliseconds; this only turns a hang into a failure
CLI_TIMEOUT_S = 30.0
CLI_SAMPLE = {"robot": 4, "world": 2}  # a second each: the in-process cases above cover the mutations
SAMPLED_ITEMS = 1  # items mutated of a list longer than four in the default run
TEXT_PATHS = 20  # key paths of each file the text mutations are tried at in the default run
SENTINEL = "FUZZ_SENTINEL"

KeyPath = tuple[str | int, ...]

# A value replacing the one at the key path: (name, original -> replacement).
VALUES: dict[str, Callable[[Any], Any]] = {
    "string": lambda v: "fuzz",
    "list": lambda v: ["fuzz", 1],
    "mapping": lambda v: {"fuzz": 1},
    "bool": lambda v: not v if isinstance(v, bool) else True,
    "null": lambda v: None,
    "nan": lambda v: math.nan,
    "+inf": lambda v: math.inf,
    "-inf": lambda v: -math.inf,
    "zero": lambda v: 0,
    "negative": lambda v: -abs(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and v else -1,
    "1e300": lambda v: 1e300,
    "10**400": lambda v: 10 ** 400,
    "long string": lambda v: "x" * 500,
    "nested lists": lambda v: _nested(MAX_DEPTH - 12),  # within the YAML depth limit: validation must cope
}
UNKNOWN_KEYS = {"unknown key": "fuzz_unknown", "long unknown key": "k" * 500}
STRUCTURE = ("delete", *UNKNOWN_KEYS)
# Raw YAML text put where the value at the key path was.
TEXT: dict[str, str | bytes] = {
    "alias": "[&fuzz 1, *fuzz]",
    "deep nesting": "[" * (MAX_DEPTH + 36) + "]" * (MAX_DEPTH + 36),
    "binary bytes": b"\xff\xfe\x00",
    "duplicate key": "",  # the key's line written twice
}
MUTATIONS = (*VALUES, *STRUCTURE, *TEXT)


def _nested(depth: int) -> Any:
    value: Any = 1
    for _ in range(depth):
        value = [value]
    return value


# --- the oracle: a small JSON Schema validator (types, bounds, enums, items, keys; $ref, anyOf and oneOf) ---------

def _alternatives(schema: dict, node: dict) -> list[dict]:
    if "$ref" in node:
        return _alternatives(schema, schema["$defs"][node["$ref"].rsplit("/", 1)[-1]])
    subs = node.get("anyOf") or node.get("oneOf")
    return [alt for sub in subs for alt in _alternatives(schema, sub)] if subs else [node]


def allows(schema: dict, node: dict, value: Any) -> bool:
    return any(_allows_one(schema, alt, value) for alt in _alternatives(schema, node))


def _allows_one(schema: dict, alt: dict, value: Any) -> bool:
    kind = alt.get("type")
    if value is None or isinstance(value, bool):
        return kind == ("null" if value is None else "boolean")
    if isinstance(value, (int, float)):
        # JSON has no NaN or infinity; a whole number is a number
        if isinstance(value, float) and not math.isfinite(value):
            return False
        if kind not in ("number", "integer") or (kind == "integer" and not isinstance(value, int)):
            return False
        return (value in alt.get("enum", [value]) and value == alt.get("const", value)
                and value >= alt.get("minimum", value) and value <= alt.get("maximum", value)
                and ("exclusiveMinimum" not in alt or value > alt["exclusiveMinimum"])
                and ("exclusiveMaximum" not in alt or value < alt["exclusiveMaximum"]))
    if isinstance(value, str):
        return (kind == "string" and len(value) >= alt.get("minLength", 0)
                and value in alt.get("enum", [value]) and value == alt.get("const", value))
    if isinstance(value, list):
        prefix = alt.get("prefixItems", [])
        return (kind == "array" and alt.get("minItems", 0) <= len(value) <= alt.get("maxItems", len(value))
                and all(allows(schema, prefix[i] if i < len(prefix) else alt.get("items", {}), v)
                        for i, v in enumerate(value)))
    if isinstance(value, dict):
        props = alt.get("properties", {})
        return (kind == "object" and all(k in value for k in alt.get("required", ()))
                and all(k in props and allows(schema, props[k], v) for k, v in value.items()))
    return False


# --- the cases --------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Kind:
    files: list[Path]
    schema: dict
    load: Callable[[Path], Any]


KINDS = {"robot": Kind(ROBOTS, robot_config_schema(), load_robot_config),
         "world": Kind(WORLDS, schema_of(World), load_world)}


@dataclass(frozen=True)
class Case:
    kind: str
    shipped: Path
    path: KeyPath
    mutation: str

    def __str__(self) -> str:
        return f"{self.shipped.name}: {dotted(self.path) or '(top level)'}: {self.mutation}"


def dotted(path: KeyPath) -> str:
    """A key path as ConfigError names it: `facades[3].start[0]`."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


def shipped_data(file: Path) -> Any:
    """A fresh copy of a shipped file's data, to mutate (unpickling is ten times faster than copy.deepcopy)."""
    return pickle.loads(_pickled(file))


@functools.lru_cache(maxsize=None)
def _pickled(file: Path) -> bytes:
    return pickle.dumps(load_yaml(file))


def key_paths(data: Any, every_item: bool) -> list[KeyPath]:
    """Every key path of `data` below the top, depth first; of a list longer than four only a seeded sample of
    items unless `every_item`."""
    rng = random.Random(0)
    out: list[KeyPath] = []

    def walk(node: Any, path: KeyPath) -> None:
        if isinstance(node, dict):
            children = list(node.items())
        elif isinstance(node, list):
            picked = range(len(node)) if every_item or len(node) <= 4 else sorted(rng.sample(range(len(node)),
                                                                                             SAMPLED_ITEMS))
            children = [(i, node[i]) for i in picked]
        else:
            return
        for part, child in children:
            out.append((*path, part))
            walk(child, (*path, part))

    walk(data, ())
    return out


def cases(kind: str, full: bool = False) -> list[Case]:
    """Every mutation of every key path that it applies to; unless `full`, of a long list's items only a seeded
    sample, and the text mutations (which test the YAML reader, whatever the key) at a seeded sample of paths."""
    out = []
    for file in KINDS[kind].files:
        data = shipped_data(file)
        paths = [(), *key_paths(data, full)]
        text_paths = paths if full else random.Random(0).sample(paths, min(TEXT_PATHS, len(paths)))
        for path in paths:
            value = _get(data, path)
            out += [Case(kind, file, path, m) for m in MUTATIONS
                    if _applies(m, path, value) and (m not in TEXT or path in text_paths)]
    return out


def _applies(mutation: str, path: KeyPath, value: Any) -> bool:
    if mutation in UNKNOWN_KEYS:
        return isinstance(value, dict)
    if not path:  # the whole file: only an unknown key is added to it
        return False
    if mutation == "duplicate key":
        return isinstance(path[-1], str)
    if mutation in VALUES:
        new = VALUES[mutation](value)
        return not (type(new) is type(value) and new == value)  # noqa: E721 (0 == False, 1 == 1.0)
    return True


def _get(data: Any, path: KeyPath) -> Any:
    for part in path:
        data = data[part]
    return data


@dataclass(frozen=True)
class Mutated:
    data: Any  # None for a text mutation: the file is not what YAML would write for any data
    text: bytes | None = None  # the file of a text mutation; a data mutation's is written when needed
    where: str = ""  # what the refusal of a text mutation must name: the line, or the byte's offset

    def content(self) -> bytes:
        return self.text if self.text is not None else flow(self.data).encode()


def flow(value: Any) -> str:
    """`value` as one line of flow-style YAML, read back as the same data: PyYAML's dumper takes longer than a
    robot config's whole load, and the text mutations and the shipped files test block style."""
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(k)}: {flow(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(flow(v) for v in value) + "]"
    if isinstance(value, float):
        if not math.isfinite(value):
            return ".nan" if math.isnan(value) else (".inf" if value > 0 else "-.inf")
        text = repr(value)
        return text if "." in text or "e" not in text else text.replace("e", ".0e")  # YAML 1.1: 1e300 is a string
    return json.dumps(value)  # strings, whole numbers, true, false, null


def mutated(case: Case) -> Mutated:
    data = shipped_data(case.shipped)
    parent, last = (_get(data, case.path[:-1]), case.path[-1]) if case.path else (None, None)
    if case.mutation in VALUES:
        parent[last] = VALUES[case.mutation](parent[last])
    elif case.mutation == "delete":
        del parent[last]
    elif case.mutation in UNKNOWN_KEYS:
        _get(data, case.path)[UNKNOWN_KEYS[case.mutation]] = 1
    else:
        return _text_mutated(data, parent, last, case.mutation)
    return Mutated(data)


def _text_mutated(data: Any, parent: Any, last: str | int, mutation: str) -> Mutated:
    """The raw text of `mutation` written where the value at the key path was."""
    original, parent[last] = parent[last], SENTINEL
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=1 << 20)  # block style, a key a line
    at = text.index(SENTINEL)
    line = text.count("\n", 0, at) + 1
    raw = TEXT[mutation]
    if isinstance(raw, bytes):
        encoded = text.encode()
        return Mutated(None, encoded.replace(SENTINEL.encode(), raw), f"offset {encoded.index(SENTINEL.encode())}")
    if mutation == "duplicate key":
        column = at - (text.rfind("\n", 0, at) + 1) - len(f"{last}: ")
        one_line = flow(original)
        raw = f"{one_line}\n{' ' * column}{last}: {one_line}"
        line += 1  # the second one is the duplicate
    return Mutated(None, text.replace(SENTINEL, raw).encode(), f"line {line}")


def must_fail(case: Case, data: Any) -> bool:
    """Whether the schema refuses the mutated file (always so for a text mutation)."""
    if data is None:
        return True
    schema = KINDS[case.kind].schema
    node, value = schema, data
    # The shipped file is valid (test_the_oracle_allows_every_shipped_file), so only what encloses the mutated key
    # needs checking: from the deepest enclosing mapping or list the schema describes in one way.
    for part in case.path[:-1]:
        alts = _alternatives(schema, node)
        below = _child(alts[0], part) if len(alts) == 1 else None
        if below is None:
            break
        node, value = below, value[part]
    return not allows(schema, node, value)


def _child(alt: dict, part: str | int) -> dict | None:
    if isinstance(part, str):
        return alt.get("properties", {}).get(part)
    prefix = alt.get("prefixItems", [])
    return prefix[part] if part < len(prefix) else alt.get("items")


# --- running a case ---------------------------------------------------------------------------------------------

class Hang(Exception):
    pass


@contextmanager
def deadline(seconds: float) -> Iterator[None]:
    def expire(signum: int, frame: Any) -> None:
        raise Hang(f"no answer within {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def load(case: Case, m: Mutated, path: Path) -> Any:
    """The loaded object or the ConfigError; any other exception propagates. A world's data mutation is built from
    the data as load_world builds it once it has read the file: reading 12 KB of YAML takes 30 ms."""
    with deadline(IN_PROCESS_TIMEOUT_S):
        try:
            if case.kind == "world" and m.data is not None:
                return world_from_data(m.data, str(path))
            path.unlink(missing_ok=True)  # replacing a file's content in place makes ext4 flush it: 2 ms a case
            path.write_bytes(m.content())
            return KINDS[case.kind].load(path)
        except ConfigError as exc:
            return exc


def _inside(key: str, outer: str) -> bool:
    return key == outer or key.startswith((outer + ".", outer + "["))


def wrong_with(case: Case, path: Path, m: Mutated, result: Any) -> list[str]:
    """What is wrong with the result of one case: nothing when it is right."""
    refused = must_fail(case, m.data)
    if not isinstance(result, ConfigError):
        return ["accepted, though the schema refuses it"] if refused else []
    lines = str(result).splitlines()
    wrong = [f"line of {len(ln)} characters: {ln[:150]}…" for ln in lines if len(ln) >= MAX_LINE_CHARS]
    wrong += [f"line does not start with the file: {ln[:150]}" for ln in lines if not ln.startswith(f"{path}: ")]
    if len(lines) != len(result.problems):
        wrong.append(f"{len(result.problems)} problems on {len(lines)} lines")
    # deleting a list item shortens the list: the list is at fault
    key = dotted(case.path[:-1] if case.mutation == "delete" and isinstance(case.path[-1], int) else case.path)
    if m.data is None:
        if len(lines) != 1 or m.where not in lines[0]:
            wrong.append(f"does not name {m.where} in one line: {str(result)[:200]}")
    elif case.mutation in UNKNOWN_KEYS:
        unknown = _join(key, UNKNOWN_KEYS[case.mutation][:20])
        if not any(p.key.startswith(unknown) for p in result.problems):
            wrong.append(f"does not name the unknown key: {str(result)[:200]}")
    elif refused:
        # the schema refuses the value at the key path, so every problem is there or inside it
        wrong += [f"names {p.key!r}: {str(p)[:200]}" for p in result.problems if not _inside(p.key, key)]
    if m.data is not None:
        # a check across keys may name another key (a sign's facade when a facade was renamed), but one in the file
        wrong += [f"names {p.key!r}, not in the file: {str(p)[:200]}" for p in result.problems
                  if not _in_file(m.data, p.key, missing=p.value is MISSING)]
    return wrong


def _in_file(data: Any, key: str, missing: bool) -> bool:
    """Whether key path `key` leads to a value in `data`; a missing key's section is enough."""
    if key == "(top level)":
        return True
    parts = [int(p) if p.isdigit() else p for p in re.findall(r"[^.\[\]]+", key)]
    if not parts:  # only a problem with the file as a whole (not YAML, the wrong kind) names no key
        return False
    for i, part in enumerate(parts):
        there = (isinstance(data, dict) and isinstance(part, str) and part in data) or (
            isinstance(data, list) and isinstance(part, int) and part < len(data))
        if not there:
            return missing and i == len(parts) - 1 and isinstance(data, (dict, list))
        data = data[part]
    return True


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def run(selected: list[Case]) -> list[str]:
    failures = []
    for case in selected:
        m, path = mutated(case), Path(f"{case.kind}.yaml")  # named as a user names a file in the working directory
        try:
            result = load(case, m, path)
        except Exception as exc:  # noqa: BLE001 (any exception but a ConfigError is the finding)
            failures.append(f"{case}: {type(exc).__name__}: {str(exc)[:200]}")
            continue
        failures += [f"{case}: {w}" for w in wrong_with(case, path, m, result)]
    return failures


@pytest.fixture(autouse=True)
def in_tmp_path(tmp_path, monkeypatch):
    """Files are named relative to the working directory, as a user names them, so the line limit measures the
    message rather than pytest's temporary path."""
    monkeypatch.chdir(tmp_path)


def _by_mutation(kind: str, full: bool) -> list[Any]:
    return [pytest.param(kind, m, full, id=f"{kind}-{m}") for m in MUTATIONS]


@pytest.mark.parametrize("kind,mutation,full", _by_mutation("robot", False) + _by_mutation("world", False))
def test_mutated_files_load_or_are_refused_clearly(kind, mutation, full):
    selected = [c for c in cases(kind, full) if c.mutation == mutation]
    assert selected, f"no {kind} case for {mutation}"
    failures = run(selected)
    assert not failures, f"{len(failures)} of {len(selected)} cases:\n" + "\n".join(failures[:40])


@pytest.mark.slow
@pytest.mark.parametrize("kind,mutation,full", _by_mutation("robot", True) + _by_mutation("world", True))
def test_every_key_path_mutated(kind, mutation, full):
    test_mutated_files_load_or_are_refused_clearly(kind, mutation, full)


# --- through the real command ---------------------------------------------------------------------------------

def _cli_sample() -> list[Any]:
    """A seeded sample of the cases the schema refuses, for each kind of file."""
    rng = random.Random(0)
    out = []
    for kind, n in CLI_SAMPLE.items():
        pool = cases(kind)
        rng.shuffle(pool)
        picked = itertools.islice((c for c in pool if must_fail(c, mutated(c).data)), n)
        out += [pytest.param(c, id=str(c)) for c in picked]
    return out


def _cli_args(kind: str, path: Path) -> list[str]:
    if kind == "robot":
        return ["config", "check", str(path)]
    # the world is read before anything is rendered
    return ["sim", "render", "--world", str(path), "--out", "render", "--pose", "0,0,0"]


def gope(*args: str) -> subprocess.CompletedProcess:
    # run from the temporary directory, on the checkout under test whatever is installed
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    return subprocess.run([sys.executable, "-m", "agent.app.cli", *args], capture_output=True, text=True,
                          timeout=CLI_TIMEOUT_S, stdin=subprocess.DEVNULL, env=env)


@pytest.mark.parametrize("case", _cli_sample())
def test_the_command_refuses_with_one_line_per_problem(case):
    m, path = mutated(case), Path(f"{case.kind}.yaml")
    error = load(case, m, path)
    path.write_bytes(m.content())  # a world's data mutation was built from the data: the command reads a file
    assert isinstance(error, ConfigError), f"{case}: loaded, though the schema refuses it"
    done = gope(*_cli_args(case.kind, path))
    assert done.returncode == 2, f"{case}: exit {done.returncode}\n{done.stderr[-2000:]}"
    assert "Traceback" not in done.stderr, done.stderr[-2000:]
    lines = done.stderr.splitlines()
    assert lines == [f"gope: error: {ln}" for ln in str(error).splitlines()], f"{case}: {done.stderr[:1000]}"
    assert all(len(ln) < MAX_LINE_CHARS for ln in lines), done.stderr[:1000]
    assert done.stdout == ""


# --- the oracle, the bounds, files of the wrong kind ---------------------------------------------------------------

@pytest.mark.parametrize("kind,file", [(k, f) for k in KINDS for f in KINDS[k].files],
                         ids=lambda v: getattr(v, "name", v))
def test_the_oracle_allows_every_shipped_file(kind, file):
    data = shipped_data(file)
    assert allows(KINDS[kind].schema, KINDS[kind].schema, data)
    KINDS[kind].load(file)
    broken = {**data, "name": 7}
    assert not allows(KINDS[kind].schema, KINDS[kind].schema, broken)


def _numbers(schema: dict, node: dict, where: str, seen: set[str]) -> Iterator[tuple[str, dict]]:
    """(where, schema) of every number a file of this schema can hold."""
    if "$ref" in node:
        name = node["$ref"].rsplit("/", 1)[-1]
        if name not in seen:
            seen.add(name)
            yield from _numbers(schema, schema["$defs"][name], name, seen)
        return
    for sub in node.get("anyOf", []) + node.get("oneOf", []) + node.get("prefixItems", []):
        yield from _numbers(schema, sub, where, seen)
    for name, sub in node.get("properties", {}).items():
        yield from _numbers(schema, sub, f"{where}.{name}", seen)
    if isinstance(node.get("items"), dict):
        yield from _numbers(schema, node["items"], f"{where}[]", seen)
    if node.get("type") in ("number", "integer"):
        yield where, node


def test_every_number_of_a_world_is_bounded():
    """A world is a street: 1e300 anywhere in it is a typo, and once crashed the renderer."""
    schema = KINDS["world"].schema
    numbers = list(_numbers(schema, schema, "World", set()))
    unbounded = [w for w, n in numbers if not ({"minimum", "exclusiveMinimum"} & n.keys()
                                                and {"maximum", "exclusiveMaximum"} & n.keys())]
    assert len(numbers) > 30 and not unbounded, unbounded


def test_a_huge_integer_in_a_float_key_is_out_of_range():
    data = shipped_data(DEFAULT_ROBOT_CONFIG)
    data["executor"]["rate_hz"] = 10 ** 400
    path = Path("robot.yaml")
    path.write_text(flow(data))
    with pytest.raises(ConfigError) as info:
        load_robot_config(path)
    maximum = _alternatives(KINDS["robot"].schema, KINDS["robot"].schema["$defs"]["ExecutorConfig"]
                            ["properties"]["rate_hz"])[0]["maximum"]
    assert len(info.value.problems) == 1 and info.value.key == "executor.rate_hz"
    assert "out of range" in str(info.value) and f"{maximum:g}" in str(info.value), str(info.value)
    assert len(str(info.value)) < MAX_LINE_CHARS


def test_a_robot_config_given_as_a_world_is_named_as_such():
    with pytest.raises(ConfigError) as info:
        load_world(DEFAULT_ROBOT_CONFIG)
    assert str(info.value) == f"{DEFAULT_ROBOT_CONFIG}: this is a robot config, not a world file"
    for file in WORLDS:  # and no world is
        world_from_data(load_yaml(file), str(file))


def check_robot_config_kind(file: Path) -> None:
    """The call load_robot_config is to make once it has read the file."""
    check_kind(load_yaml(file), str(file), RobotConfigFile, "a robot config", {"a world file": WORLD_FILE_KEYS})


def test_the_keys_that_name_a_kind_of_file_are_its_required_keys():
    assert set(WORLD_FILE_KEYS) == required_keys(World)
    assert set(ROBOT_CONFIG_KEYS) == required_keys(RobotConfigFile)


@pytest.mark.parametrize("file", WORLDS, ids=lambda f: f.name)
def test_a_world_is_not_a_robot_config(file):
    with pytest.raises(ConfigError) as info:
        check_robot_config_kind(file)
    assert str(info.value) == f"{file}: this is a world file, not a robot config"
    for robot in ROBOTS:  # and no robot config is
        check_robot_config_kind(robot)


@pytest.mark.parametrize("file", WORLDS, ids=lambda f: f.name)
def test_a_world_given_to_config_check_is_named_as_such(file):
    with pytest.raises(ConfigError) as info:
        load_robot_config(file)
    assert str(info.value) == f"{file}: this is a world file, not a robot config"
