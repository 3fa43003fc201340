"""The `gope` command: help everywhere, plan in text and JSON, bad input as one line and exit status 2."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from agent import __version__
from agent.app.cli import build_parser


def gope(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.app.cli", *args], capture_output=True, text=True,
                          timeout=timeout, stdin=subprocess.DEVNULL)


def _all_command_paths() -> list[list[str]]:
    import argparse

    paths: list[list[str]] = []

    def walk(parser: argparse.ArgumentParser, prefix: list[str]) -> None:
        paths.append(prefix)
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    walk(sub, prefix + [name])

    walk(build_parser(), [])
    return paths


@pytest.mark.parametrize("path", _all_command_paths(), ids=lambda p: " ".join(p) or "gope")
def test_every_command_has_help(path, capsys):
    from agent.app.cli import main

    with pytest.raises(SystemExit) as info:
        main([*path, "--help"])
    assert info.value.code == 0
    assert "usage: gope" in capsys.readouterr().out


def _parser_at(path: list[str]):
    import argparse

    parser = build_parser()
    for name in path:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[name]
    return parser


@pytest.mark.parametrize("path", _all_command_paths(), ids=lambda p: " ".join(p) or "gope")
def test_every_option_says_what_it_does(path):
    import argparse

    silent = [a.dest for a in _parser_at(path)._actions
              if not isinstance(a, argparse._SubParsersAction) and not a.help]
    assert silent == []


def _options(parser) -> list[list[str]]:
    return [action.option_strings or [action.dest] for action in parser._actions]


def _commands(parser) -> dict:
    return next(a for a in parser._actions if a.dest == "command").choices


@pytest.mark.parametrize("command", [p[0] for p in _all_command_paths() if len(p) == 1])
def test_naming_a_command_builds_its_arguments_only(command):
    # `gope COMMAND ...` adds COMMAND's arguments alone (start-up time): they must be the whole parser's.
    full, lazy = build_parser(), build_parser(command)
    assert _options(_commands(lazy)[command]) == _options(_commands(full)[command])
    others = [name for name, sub in _commands(lazy).items() if name != command and _options(sub) != [["-h", "--help"]]]
    assert others == []


def test_version():
    res = gope("--version")
    assert res.returncode == 0 and __version__ in res.stdout


def test_plan_prints_the_guidance_text():
    # POI 20° left at 6 m; facade normal (-0.8, 0.6); sign at 4% of the image, optimum 10%.
    res = gope("plan", "--bearing-deg", "20", "--z-depth", "6", "--normal=-0.8,0.6", "--height-ratio", "0.04")
    assert res.returncode == 0, res.stderr
    assert res.stdout.startswith("1. Turn left by 20° for POI centralization 2. Go straight")


def test_plan_json_lands_on_the_viewpoint():
    res = gope("plan", "--bearing-deg", "20", "--z-depth", "6", "--normal=-0.8,0.6", "--height-ratio", "0.04",
               "--json")
    out = json.loads(res.stdout)
    assert set(out) >= {"center_turn_deg", "turn1_deg", "distance_m", "turn2_deg", "text"}
    # Independent check: the viewpoint is P + (6 * 0.04 / 0.10) * n, seen from the camera on the rotation centre.
    p = (6.0, 6.0 * math.tan(math.radians(20)))
    target = (p[0] - 0.8 * 2.4, p[1] + 0.6 * 2.4)
    heading = math.radians(out["center_turn_deg"] + out["turn1_deg"])
    end = (out["distance_m"] * math.cos(heading), out["distance_m"] * math.sin(heading))
    assert math.dist(end, target) < 1e-6
    final_yaw = math.radians(out["center_turn_deg"] + out["turn1_deg"] + out["turn2_deg"])
    assert math.isclose(math.cos(final_yaw - math.atan2(-0.6, 0.8)), 1.0, abs_tol=1e-9)


@pytest.mark.parametrize("args, words", [
    (["--bearing-deg", "120", "--z-depth", "6", "--normal=-0.8,0.6", "--height-ratio", "0.04"], "behind"),
    (["--bearing-deg", "10", "--z-depth", "-1", "--normal=-0.8,0.6", "--height-ratio", "0.04"], "z"),
    (["--bearing-deg", "10", "--z-depth", "6", "--normal=0,0", "--height-ratio", "0.04"], "normal"),
    (["--bearing-deg", "10", "--z-depth", "6", "--normal=abc", "--height-ratio", "0.04"], "--normal"),
    (["--bearing-deg", "10", "--z-depth", "6", "--normal=-1,0", "--height-ratio", "0.04", "--method", "paper"],
     "center"),
])
def test_plan_bad_input_is_one_clear_line(args, words):
    res = gope("plan", *args)
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert words in res.stderr.lower(), res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_no_command_prints_help_and_fails():
    res = gope()
    assert res.returncode == 2 and "usage: gope" in res.stdout


def test_a_negative_start_is_a_value_not_an_option(tmp_path):
    res = gope("dry-run", "--start", "-1,2,3", "--out", str(tmp_path))
    # read as the start pose: refused for where it is, not as an unknown option
    assert res.returncode == 2 and res.stderr.strip().startswith("gope: error: --start = [-1.0, 2.0,")
    assert "walkable" in res.stderr and len(res.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("make_bad", [lambda p: p.write_text("x") and p, lambda p: p.write_text("x") and p / "sub"])
def test_an_output_folder_that_cannot_be_one_is_one_line(tmp_path, make_bad):
    bad = make_bad(tmp_path / "a_file")
    res = gope("sim", "render", "--pose", "47,3,90", "--out", str(bad))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.startswith(f"gope: error: --out {bad}: ") and len(res.stderr.strip().splitlines()) == 1


def test_usage_errors_are_one_line_naming_the_command():
    res = gope("dry-run", "--bogus")
    assert res.returncode == 2 and res.stdout == ""
    assert res.stderr.strip() == "gope: error: unrecognized arguments: --bogus (see `gope --help`)"
    res = gope("plan", "--bearing-deg", "x")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1
    assert res.stderr.startswith("gope: error: plan: argument --bearing-deg: invalid float value: 'x'")
