"""The config engine on sections of its own: a section behaves as a frozen dataclass, `build` is strict and names
every problem, and the JSON Schema describes what `build` accepts. (The shipped configs and worlds are fuzzed
against their schema in tests/app/test_input_fuzz.py.)"""

from __future__ import annotations

import dataclasses
import pickle
from dataclasses import field
from typing import Annotated, Literal

import pytest

from agent.kernel.config_error import ConfigError
from agent.kernel.validation import build, choice_of, invalid, required_keys, schema_of, section, spec

Share = Annotated[float, spec(ge=0, le=1)]


@section
class Wheel:
    radius_m: float = spec(ge=0.01, le=1)
    count: int = spec(2, ge=1, le=8)


@section
class Sim:
    driver: Literal["sim"]
    noise: float = 0.0


@section
class Serial:
    driver: Literal["serial"]
    port: str
    baud: Literal[9600, 115200] = 115200


@section
class Robot:
    name: str
    wheel: Wheel
    link: choice_of(Sim, Serial)  # type: ignore[valid-type]
    shares: tuple[Share, ...] = ()
    colour: tuple[int, int, int] | None = None
    device: str | int = 0
    enabled: bool = True
    tags: tuple[str, ...] = field(default=("a",), compare=False)

    def __post_init__(self) -> None:
        if self.name == "bad":
            raise invalid("name", self.name, "a better name")


GOOD = {"name": "r", "wheel": {"radius_m": 0.1}, "link": {"driver": "serial", "port": "/dev/ttyUSB0"}}


def problems(data: dict) -> list[tuple[str, str]]:
    with pytest.raises(ConfigError) as info:
        build(Robot, data, "robot.yaml")
    return [(p.key, p.expected) for p in info.value.problems]


def test_a_good_file_builds_with_its_defaults():
    robot = build(Robot, GOOD, "robot.yaml")
    assert robot.wheel == Wheel(0.1, 2) and robot.link == Serial("serial", "/dev/ttyUSB0", 115200)
    assert robot.shares == () and robot.colour is None and robot.enabled is True and robot.tags == ("a",)


def test_a_whole_number_is_a_number_and_a_list_a_tuple():
    robot = build(Robot, {**GOOD, "wheel": {"radius_m": 1}, "shares": [0, 0.5], "colour": [1, 2, 3]}, "r.yaml")
    assert robot.wheel.radius_m == 1.0 and type(robot.wheel.radius_m) is float
    assert robot.shares == (0.0, 0.5) and robot.colour == (1, 2, 3)


@pytest.mark.parametrize("change, key, expected", [
    ({"name": 3}, "name", "expected a string"),
    ({"name": ""}, "name", "expected a non-empty string"),
    ({"enabled": 1}, "enabled", "expected true or false"),
    ({"wheel": {"radius_m": True}}, "wheel.radius_m", "expected a number"),
    ({"wheel": {"radius_m": "0.1"}}, "wheel.radius_m", "expected a number"),
    ({"wheel": {"radius_m": float("nan")}}, "wheel.radius_m", "expected a finite number"),
    ({"wheel": {"radius_m": 10 ** 400}}, "wheel.radius_m", "out of range: expected a value ≤ 1"),
    ({"wheel": {"radius_m": 0.0}}, "wheel.radius_m", "out of range: expected a value ≥ 0.01"),
    ({"wheel": {"radius_m": 0.1, "count": 2.0}}, "wheel.count", "expected a whole number"),
    ({"wheel": {"radius_m": 0.1, "count": 9}}, "wheel.count", "out of range: expected a value ≤ 8"),
    ({"wheel": {}}, "wheel.radius_m", "missing key"),
    ({"wheel": {"radius_m": 0.1, "radius": 1}}, "wheel.radius", "unknown key; did you mean 'radius_m'?"),
    ({"wheel": [0.1]}, "wheel", "expected a mapping"),
    ({"shares": [0.5, 2]}, "shares[1]", "out of range: expected a value ≤ 1"),
    ({"shares": 0.5}, "shares", "expected a list"),
    ({"colour": [1, 2]}, "colour", "expected 3 items, got 2"),
    ({"colour": [1, 2, "x"]}, "colour[2]", "expected a whole number"),
    ({"device": 1.5}, "device", "expected a string or a whole number"),
    ({"link": {"port": "p"}}, "link.driver", "missing key: expected one of 'sim', 'serial'"),
    ({"link": {"driver": "seriel"}}, "link.driver", "expected one of 'sim', 'serial' (did you mean 'serial'?)"),
    ({"link": {"driver": "sim", "port": "p"}}, "link.port", "not a key of the sim driver; valid keys: driver, noise"),
    ({"link": {"driver": "serial", "port": "p", "baud": True}}, "link.baud", "expected one of 9600, 115200"),
    ({"name": "bad"}, "name", "a better name"),
])
def test_each_mistake_is_named_at_its_key(change, key, expected):
    assert problems({**GOOD, **change}) == [(key, expected)]


def test_every_mistake_is_named_at_once_in_field_order():
    found = problems({"wheel": {"radius_m": 5}, "link": {"driver": "sim"}, "enabled": "yes", "extra": 1})
    assert found == [("name", "missing key"), ("wheel.radius_m", "out of range: expected a value ≤ 1"),
                     ("enabled", "expected true or false"), ("extra", "unknown key; valid keys: name, wheel, link, "
                                                                      "shares, colour, device, enabled, tags")]


def test_a_section_is_a_frozen_dataclass():
    wheel = Wheel(0.1)
    assert dataclasses.is_dataclass(wheel) and [f.name for f in dataclasses.fields(wheel)] == ["radius_m", "count"]
    assert repr(wheel) == "Wheel(radius_m=0.1, count=2)"
    assert wheel == Wheel(radius_m=0.1, count=2) != Wheel(0.2) and hash(wheel) == hash(Wheel(0.1, 2))
    assert wheel != (0.1, 2)
    with pytest.raises(dataclasses.FrozenInstanceError):
        wheel.count = 3  # type: ignore[misc]
    assert dataclasses.replace(wheel, count=4) == Wheel(0.1, 4) and dataclasses.asdict(wheel) == {"radius_m": 0.1,
                                                                                                 "count": 2}
    assert pickle.loads(pickle.dumps(wheel)) == wheel
    robot = build(Robot, GOOD, "robot.yaml")
    assert robot == dataclasses.replace(robot, tags=("b",))  # a field with compare=False
    with pytest.raises(ConfigError, match="a better name"):  # replace runs the section's own check again
        dataclasses.replace(robot, name="bad")


@pytest.mark.parametrize("make, message", [
    (lambda: Wheel(), "missing required argument: 'radius_m'"),
    (lambda: Wheel(0.1, 2, 3), "takes 2 positional arguments but 3 were given"),
    (lambda: Wheel(0.1, radius_m=0.2), "multiple values for argument 'radius_m'"),
    (lambda: Wheel(0.1, size=1), "unexpected keyword argument 'size'"),
])
def test_a_wrong_call_is_a_type_error_as_for_any_class(make, message):
    with pytest.raises(TypeError, match=message):
        make()


def test_the_schema_describes_what_build_accepts():
    schema = schema_of(Robot)
    assert schema["required"] == ["name", "wheel", "link"] and schema["additionalProperties"] is False
    props, defs = schema["properties"], schema["$defs"]
    assert defs["Wheel"]["properties"]["radius_m"] == {"type": "number", "minimum": 0.01, "maximum": 1}
    assert defs["Wheel"]["properties"]["count"]["default"] == 2
    assert props["link"]["discriminator"] == {"propertyName": "driver", "mapping": {"sim": "#/$defs/Sim",
                                                                                    "serial": "#/$defs/Serial"}}
    assert defs["Serial"]["properties"]["baud"]["enum"] == [9600, 115200]
    assert props["shares"] == {"type": "array", "items": {"type": "number", "minimum": 0, "maximum": 1},
                               "default": []}
    assert props["colour"]["anyOf"][1] == {"type": "null"}
    assert props["colour"]["anyOf"][0]["prefixItems"] == [{"type": "integer"}] * 3
    assert props["device"]["anyOf"] == [{"type": "string", "minLength": 1}, {"type": "integer"}]
    assert required_keys(Robot) == {"name", "wheel", "link"}


def test_a_config_error_crosses_processes_whole():
    """A worker pool pickles a worker's exception to the parent: a ConfigError arrives with its message, its
    attributes and every problem, and a missing value is still MISSING."""
    from agent.kernel.config_error import MISSING

    one = ConfigError("robot.yaml", "perception.vanishing_normals", True, "set normal_source: fit")
    two = ConfigError.of([one, ConfigError("robot.yaml", "camera.width", MISSING, "a required key")])
    for error in (one, two):
        back = pickle.loads(pickle.dumps(error))
        assert type(back) is ConfigError and str(back) == str(error)
        assert [(p.source, p.key, p.value, p.expected) for p in back.problems] == \
            [(p.source, p.key, p.value, p.expected) for p in error.problems]
    assert pickle.loads(pickle.dumps(two)).problems[1].value is MISSING
