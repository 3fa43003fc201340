"""load_yaml: every shipped config reads as yaml.safe_load reads it, and every bad file is one short ConfigError
line naming the file, the problem and, where there is one, the line — quickly, whatever the file holds."""

from __future__ import annotations

import datetime
import os
import random
import re
import time
from pathlib import Path

import pytest
import yaml

from agent.kernel.config_error import ConfigError
from agent.kernel.yaml_input import MAX_BYTES, MAX_DEPTH, load_yaml

REPO = Path(__file__).resolve().parents[2]
SHIPPED = sorted((REPO / "configs" / "robots").glob("*.yaml")) + sorted((REPO / "configs" / "worlds").glob("*.yaml"))


@pytest.fixture(autouse=True)
def in_tmp_path(tmp_path, monkeypatch):
    """Files are named relative to a temporary directory, as a user names `configs/robots/sim.yaml`, so the length
    limit on messages measures the message rather than pytest's temporary path."""
    monkeypatch.chdir(tmp_path)


def refused(path: Path, *, within_s: float = 0.5) -> str:
    """The ConfigError message for `path`, checked to be one line under 200 characters that starts with the file."""
    start = time.perf_counter()
    with pytest.raises(ConfigError) as info:
        load_yaml(path)
    elapsed = time.perf_counter() - start
    message = str(info.value)
    assert elapsed < within_s, f"took {elapsed:.2f} s: {message[:200]}"
    assert "\n" not in message and len(message) < 200, message[:500]
    assert message.startswith(f"{path}: "), message
    return message


def write(content: str | bytes, name: str = "config.yaml") -> Path:
    path = Path(name)
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def line_of(text: str, needle: str, occurrence: int = 1) -> int:
    """1-based line of the n-th line containing `needle`, found in the test's own text."""
    hits = [i for i, line in enumerate(text.splitlines(), start=1) if needle in line]
    return hits[occurrence - 1]


# --- files that are not YAML text ---

def test_png_is_not_a_text_file():
    png = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\x00\x00\x01\x00\x00\x00\x01\x08\x06\x00\x00\x00\x1f\x15\xc4\x89"
    message = refused(write(png, "robot.png"))
    assert "not a text file" in message and "0x89" in message and "offset 0" in message


def test_latin1_bytes_name_the_offset():
    data = "name: café\n".encode("latin-1")
    message = refused(write(data))
    assert "not a text file" in message and "0xe9" in message and f"offset {data.index(0xE9)}" in message


def test_nul_byte_in_utf8_names_the_line():
    message = refused(write(b"name: sim\nbase: x\x00y\n"))
    assert "not a text file" in message and "line 2" in message


def test_utf8_bom_is_fine():
    assert load_yaml(write("\ufeffname: sim\n")) == {"name": "sim"}


def test_directory_is_named_as_such():
    Path("configs").mkdir()
    assert "directory" in refused(Path("configs"))


def test_missing_file():
    assert refused(Path("nope.yaml")).endswith("file not found")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs named pipes")
def test_named_pipe_is_refused_without_blocking():
    os.mkfifo("pipe.yaml")
    assert "not a regular file" in refused(Path("pipe.yaml"))


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root reads any file")
def test_unreadable_file():
    path = write("name: sim\n")
    path.chmod(0)
    assert "cannot be read (Permission denied)" in refused(path)


def test_oversized_file_is_refused_before_parsing():
    # Valid YAML (one long comment), so only the size can refuse it.
    path = write("#" + "x" * MAX_BYTES + "\n")
    assert "too large" in refused(path)
    assert load_yaml(write("#" + "x" * (MAX_BYTES - 2) + "\n", "at_limit.yaml")) is None


# --- anchors, aliases, nesting, documents ---

def billion_laughs(levels: int) -> str:
    """Key number n holds 9**n strings, through nine aliases of the key before it."""
    names = "abcdefghijklmnopqrstuvwxyz"[:levels]
    lines = [f'{names[0]}: &{names[0]} [' + ",".join(['"lol"'] * 9) + "]"]
    lines += [f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]" for prev, name in zip(names, names[1:])]
    return "\n".join(lines) + "\n"


def test_billion_laughs_is_refused_quickly():
    def strings(value):
        return sum(strings(v) for v in value) if isinstance(value, list) else 1

    assert strings(yaml.safe_load(billion_laughs(3))["c"]) == 9 ** 3  # the bomb is real, defused here by size
    text = billion_laughs(9)  # 387 million strings from a few hundred bytes
    assert len(text) < 2000
    message = refused(write(text), within_s=0.5)
    assert "aliases are not allowed" in message and "line 1" in message


def test_anchor_and_alias_name_their_line():
    anchored = "name: sim\nbase:\n  defaults: &base {driver: sim}\n"
    message = refused(write(anchored))
    assert "aliases are not allowed" in message and f"line {line_of(anchored, '&base')}" in message
    aliased = "name: sim\nbase: *base\n"  # an alias with no anchor is refused as an alias too
    message = refused(write(aliased, "aliased.yaml"))
    assert "aliases are not allowed" in message and f"line {line_of(aliased, '*base')}" in message


def test_merge_keys_are_refused():
    text = "base:\n  driver: sim\n  <<: {driver: dynamixel}\n"
    message = refused(write(text))
    assert "merge" in message and f"line {line_of(text, '<<')}" in message


@pytest.mark.parametrize("levels", [3000, MAX_BYTES // 2])
def test_deep_flow_nesting_is_refused_quickly(levels):
    message = refused(write("[" * levels + "]" * levels))
    assert f"deeper than {MAX_DEPTH}" in message and "line 1" in message


def test_deep_block_nesting_names_the_line():
    # Mapping number d (1-based) opens on line d, so the first one too deep opens on line MAX_DEPTH + 1.
    text = "".join("  " * i + f"k{i}:\n" for i in range(3 * MAX_DEPTH)) + "  " * 3 * MAX_DEPTH + "leaf\n"
    message = refused(write(text))
    assert f"deeper than {MAX_DEPTH}" in message and f"line {MAX_DEPTH + 1}" in message


def test_nesting_up_to_the_cap_loads():
    expected: list = []
    for _ in range(MAX_DEPTH - 1):
        expected = [expected]
    assert load_yaml(write("[" * MAX_DEPTH + "]" * MAX_DEPTH)) == expected


@pytest.mark.parametrize("text", ["name: sim\n---\nname: other\n", "---\nname: sim\n---\nname: other\n",
                                  "name: sim\n--- \n"])
def test_more_than_one_document_is_refused(text):
    message = refused(write(text))
    assert "more than one YAML document" in message and f"line {line_of(text, '---', text.count('---'))}" in message


def test_one_marked_document_is_fine():
    assert load_yaml(write("---\nname: sim\n...\n")) == {"name": "sim"}


# --- duplicate and odd keys ---

NESTED_DUPLICATES = {
    "top": ("name: sim\nbase:\n  driver: sim\nname: other\n", "name"),
    "level 2": ("name: sim\nbase:\n  driver: sim\n  wheel_radius_m: 0.05\n  driver: dynamixel\n", "driver"),
    "level 3": ("base:\n  sim:\n    slip_sigma: 0.01\n    slip_sigma: 0.02\ncamera: {}\n", "slip_sigma"),
    "in a list": ("pois:\n  - name: A\n    text: A\n  - name: B\n    text: B\n    name: C\n", "name"),
    "flow": ("camera:\n  mount: {x_m: 0.1,\n          x_m: 0.2}\n", "x_m"),
}


@pytest.mark.parametrize("case", NESTED_DUPLICATES, ids=str)
def test_duplicate_keys_name_the_key_and_both_lines(case):
    text, key = NESTED_DUPLICATES[case]
    hits = [i for i, line in enumerate(text.splitlines(), start=1) if re.search(rf"[\s{{,]{key}:|^{key}:", line)]
    first, second = hits[-2], hits[-1]  # the in-a-list case has an earlier `name` in another mapping
    message = refused(write(text))
    assert "duplicate key" in message and repr(key) in message, message
    assert f"line {first}" in message and f"line {second}" in message, message


def test_keys_that_read_as_the_same_value_are_duplicates():
    # 0x10 and 16 are both the integer 16: safe_load would silently keep one.
    message = refused(write("0x10: a\n16: b\n"))
    assert "duplicate key 16" in message and "line 1" in message and "line 2" in message


def test_same_key_in_different_mappings_is_fine():
    text = "a:\n  name: x\nb:\n  name: y\nc: [{name: z}, {name: w}]\n"
    assert load_yaml(write(text)) == yaml.safe_load(text)


def test_non_string_keys_are_returned_as_read():
    text = "2: x\nnull: y\n3.5: z\ntrue: w\n2001-01-01: d\n"
    assert load_yaml(write(text)) == yaml.safe_load(text) == {
        2: "x", None: "y", 3.5: "z", True: "w", datetime.date(2001, 1, 1): "d"}


@pytest.mark.parametrize("text", ["[a]: b\n", "? {a: 1}\n: b\n", "name: sim\n? [x, y]\n: 1\n"])
def test_list_and_mapping_keys_are_a_config_error(text):
    assert "key" in refused(write(text))


def test_long_keys_anchors_and_tags_keep_the_message_short():
    long = "k" * 5000
    assert "duplicate key" in refused(write(f"? {long}\n: 1\n? {long}\n: 2\n", "key.yaml"))  # `?`: no 1024 limit
    assert "aliases are not allowed" in refused(write(f"a: &{long} 1\n", "anchor.yaml"))
    assert "not valid YAML" in refused(write(f"a: !{long} 1\n", "tag.yaml"))


# --- values and syntax ---

@pytest.mark.parametrize("value", ["2001-13-01", "!!int twelve", "!!bool maybe", "!!timestamp soon",
                                   "!!float fast"])
def test_values_pyyaml_chokes_on_are_config_errors(value):
    text = f"name: sim\nbase:\n  ticks_per_rev: {value}\n"
    assert "line 3" in refused(write(text))


def test_only_safe_tags_are_constructed():
    text = "name: !!python/object/apply:os.system ['echo hacked']\n"
    assert "not valid YAML" in refused(write(text))


@pytest.mark.parametrize("text, line", [("name: sim\ncamera: [unclosed\n", 3), ("base:\n\tdriver: sim\n", 2),
                                        ("name: sim\n  driver: x\n", 2)])
def test_syntax_errors_keep_their_message(text, line):
    message = refused(write(text))
    assert re.search(rf"is not valid YAML \(.+ at line {line}, column \d+\)$", message), message


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n", "   \n"])
def test_empty_file_is_none(text):
    assert load_yaml(write(text)) is None


def test_path_may_be_a_string():
    assert load_yaml(str(write("name: sim\n"))) == {"name": "sim"}


# --- shipped files and corrupted copies of them ---

def test_configs_are_shipped():
    assert {p.parent.name for p in SHIPPED} == {"robots", "worlds"}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_shipped_file_reads_as_safe_load_reads_it(path):
    assert load_yaml(path) == yaml.safe_load(path.read_text(encoding="utf-8"))


def corrupt(data: bytes, rng: random.Random) -> bytes:
    at = rng.randrange(len(data))
    kind = rng.choice(["flip", "truncate", "insert"])
    if kind == "flip":
        return data[:at] + bytes([data[at] ^ (1 << rng.randrange(8))]) + data[at + 1:]
    if kind == "truncate":
        return data[:at]
    return data[:at] + rng.choice([b"\t", b":", b": ", b"[", b"]", b"{", b"}", b"- ", b"&a ", b"*a"]) + data[at:]


def test_corrupted_configs_load_or_raise_config_error():
    rng = random.Random(0)
    outcomes = {"loaded": 0, "refused": 0}
    start = time.perf_counter()
    for i in range(100):
        source = SHIPPED[i % len(SHIPPED)]
        path = write(corrupt(source.read_bytes(), rng), f"variant{i}.yaml")
        try:
            load_yaml(path)
            outcomes["loaded"] += 1
        except ConfigError as exc:
            message = str(exc)
            assert message.startswith(f"{path}: ") and "\n" not in message and len(message) < 200, message
            outcomes["refused"] += 1
    assert time.perf_counter() - start < 5.0
    assert outcomes["loaded"] and outcomes["refused"], outcomes  # both paths exercised
