"""`gope poi add` and `gope poi capture` on copies of a shipped robot config.

add: the file keeps every comment and line it had, loads, and holds exactly the POI asked for; a refusal is one
line, exit 2, and leaves the file as it was. capture: an OpenCV camera replays a rendered frame of the tiny street;
the templates it saves are the sign's board (the sign's true height in the frame follows from them) and the POI
matcher accepts the sign with them.
"""

from __future__ import annotations

import dataclasses
import difflib
import io
import json
import math
import os
import re
import stat
from pathlib import Path

import cv2
import numpy as np
import pytest

from agent.app.assembly import camera_intrinsics, make_perception
from agent.app.poi_capture import sign_crop
from agent.app.real_run import poi_specs_from_config
from agent.app.robot_config import ROBOT_CONFIG_DIR, load_robot_config
from agent.config import MapPose, PoiConfig
from agent.kernel.interfaces import Frame
from mocks.mock_camera import camera_world_pose
from mocks.renderer import Renderer
from mocks.world import load_world, optimal_distance_m
from tests.app.test_hw_commands import gope

TINY_WORLD = Path(__file__).resolve().parent.parent / "fixtures" / "tiny_street.yaml"
SHIPPED = ROBOT_CONFIG_DIR / "turtlebot3_burger.yaml"


# --- a shipped config on a camera that replays one frame -----------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class View:
    image: np.ndarray
    base_pose: tuple[float, float, float]  # of the robot that saw it, on the tiny street's map
    sign_height_ratio: float | None        # the CU sign's true image height over the image height


def cu_view(turn_deg: float = 0.0) -> View:
    """What the shipped TurtleBot3 config's camera sees from the CU sign's viewpoint (straight in front of it, where
    it fills 10 % of the image height), the base turned `turn_deg` away."""
    world, cfg = load_world(TINY_WORLD), load_robot_config(SHIPPED)
    intrinsics, mount = camera_intrinsics(cfg), cfg.camera.mount
    sign = world.sign("CU")
    distance = optimal_distance_m(sign.height_m, intrinsics.fy, intrinsics.height)
    yaw = sign.normal_yaw_rad + math.pi + math.radians(turn_deg)
    camera_x = sign.x_m + distance * math.cos(sign.normal_yaw_rad)
    camera_y = sign.y_m + distance * math.sin(sign.normal_yaw_rad)
    base = (camera_x - mount.x_m * math.cos(yaw), camera_y - mount.x_m * math.sin(yaw), yaw)
    render = Renderer(world, intrinsics).render(*camera_world_pose(*base, mount))
    seen = render.sign("CU")
    ratio = None if seen is None else float(np.ptp(seen.quad[:, 1])) / intrinsics.height
    return View(render.color, base, ratio)


def replaying_config(folder: Path, image: np.ndarray, port: str | None = None) -> Path:
    """The shipped config copied into `folder` as a user would edit it: the camera replays `image` (and the base
    talks to `port`); every other line, comments included, as shipped."""
    frames = folder / "frames"
    frames.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(frames / "img_000.png"), image)
    text, n = re.subn(r"(?m)^(  device:) *0\b", rf'\1 "{frames / "img_%03d.png"}"', SHIPPED.read_text())
    assert n == 1, "the shipped config's camera line changed: update this test"
    if port is not None:
        text, n = re.subn(r"(?m)^(  port:) *\S+", rf"\1 {port}", text)
        assert n == 1
    path = folder / SHIPPED.name
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def sign_in_view() -> View:
    return cu_view()


@pytest.fixture
def config(tmp_path, sign_in_view) -> Path:
    return replaying_config(tmp_path, sign_in_view.image)


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# --- add -----------------------------------------------------------------------------------------------------------

def test_add_keeps_every_comment_and_loads_as_the_poi_asked_for(config, capsys):
    before = config.read_text()
    code, out, err = gope(capsys, "poi", "add", "--config", str(config), "--name", "Lotte Tour", "--text",
                          "LOTTE TOUR", "--sign-height-m", "0.6", "--map-pose", "-1.5,2,-90")  # a leading minus
    assert code == 0 and err == "", err
    assert "added POI 'Lotte Tour' as pois[0]" in out
    after = config.read_text()
    diff = [d for d in difflib.ndiff(before.splitlines(), after.splitlines()) if d[:1] in "+-"]
    assert [d for d in diff if d.startswith("-")] == ["- pois: []"]  # the one line changed; nothing else went
    assert diff[1] == "+ pois:"
    pois = load_robot_config(config).pois
    assert pois == (PoiConfig(name="Lotte Tour", text="LOTTE TOUR", sign_height_m=0.6,
                              map_pose=MapPose(x_m=-1.5, y_m=2.0, yaw_deg=-90.0)),)


def test_a_second_poi_is_appended_below_the_first_indented_alike(config, capsys):
    for name in ("A", "B"):
        assert gope(capsys, "poi", "add", "--config", str(config), "--name", name, "--text", name)[0] == 0
    assert config.read_text().endswith('pois:\n  - name: "A"\n    text: "A"\n  - name: "B"\n    text: "B"\n')
    assert [p.name for p in load_robot_config(config).pois] == ["A", "B"]


AWKWARD = ["Lotte: Tour", 'the "best" café', "롯데리아", "yes", "1.5", "null", "# not a comment", "- dash",
           "{braces}, [brackets]", "back\\slash", "tab\there", "  padded  ", "'single'", "%&*!|>@`"]


def test_awkward_names_and_texts_are_quoted_to_read_back_exactly(config, capsys):
    for name in AWKWARD:
        code, _, err = gope(capsys, "poi", "add", "--config", str(config), "--name", name, "--text", name)
        assert code == 0, err
    assert [(p.name, p.text) for p in load_robot_config(config).pois] == [(n, n) for n in AWKWARD]


LAYOUTS = {  # the end of a config file -> a way of writing its POIs there
    "no pois key": "",
    "block list, a comment after it": "pois:\n  - name: A   # the first\n    text: A\n  # more to come\n",
    "indentless block list": "pois:\n- name: A\n  text: A\n",
    "flow list": "pois: [{name: A, text: A}]  # one\n",
    "flow items": "pois:\n  - {name: A, text: A}\n",
}


@pytest.mark.parametrize("layout", LAYOUTS.values(), ids=LAYOUTS.keys())
def test_add_works_on_every_way_of_writing_the_list(config, capsys, layout):
    config.write_text(config.read_text().replace("pois: []\n", layout))
    before = load_robot_config(config)
    comments = [line[line.index("#"):] for line in config.read_text().splitlines() if "#" in line]
    code, _, err = gope(capsys, "poi", "add", "--config", str(config), "--name", "Lotte: Tour", "--text", "LT",
                        "--map-pose", "1,-2,45")
    assert code == 0, err
    after = load_robot_config(config)
    assert after.pois == before.pois + (PoiConfig(name="Lotte: Tour", text="LT", map_pose=MapPose(1.0, -2.0, 45.0)),)
    assert dataclasses.replace(after, pois=before.pois) == before
    lines = config.read_text().splitlines()
    assert all(any(line.endswith(c) for line in lines) for c in comments)


def test_a_poi_in_the_middle_of_the_file_grows_there(config, capsys):
    text = config.read_text().replace("pois: []\n", "")
    config.write_text(text.replace("executor:\n", "pois:\n  - name: A\n    text: A\nexecutor:\n"))
    assert gope(capsys, "poi", "add", "--config", str(config), "--name", "B", "--text", "B")[0] == 0
    assert '    text: A\n  - name: "B"\n    text: "B"\nexecutor:\n' in config.read_text()


def test_windows_line_ends_stay(config, capsys):
    config.write_bytes(config.read_bytes().replace(b"\n", b"\r\n"))
    assert gope(capsys, "poi", "add", "--config", str(config), "--name", "A", "--text", "A")[0] == 0
    data = config.read_bytes()
    assert data.count(b"\n") == data.count(b"\r\n")
    assert load_robot_config(config).pois[0].name == "A"


def test_templates_are_referenced_relative_to_the_config(capsys, sign_in_view, tmp_path):
    config = replaying_config(tmp_path / "robot", sign_in_view.image)
    (config.parent / "signs").mkdir()
    inside, outside = config.parent / "signs" / "cu.png", tmp_path / "cu.png"
    for path in (inside, outside):
        cv2.imwrite(str(path), sign_in_view.image[:40, :90])
    code, out, _ = gope(capsys, "poi", "add", "--config", str(config), "--name", "CU", "--text", "CU",
                        "--template", str(inside), str(outside), "--json")
    assert code == 0
    assert json.loads(out)["poi"]["templates"] == ["signs/cu.png", str(outside.resolve())]
    cfg = load_robot_config(config)
    assert [cfg.resolve(t) for t in cfg.pois[0].templates] == [inside.resolve(), outside.resolve()]


def test_json_is_exactly_one_object_on_stdout(config, capsys):
    code, out, err = gope(capsys, "poi", "add", "--config", str(config), "--name", "CU", "--text", "CU",
                          "--sign-height-m", "0.6", "--json")
    assert code == 0 and err == ""
    assert json.loads(out) == {"config": str(config), "index": 0,
                               "poi": {"name": "CU", "text": "CU", "templates": [], "sign_height_m": 0.6,
                                       "map_pose": None}}


def test_the_file_keeps_its_permissions_and_no_temporary_file_is_left(config, capsys):
    os.chmod(config, 0o640)
    assert gope(capsys, "poi", "add", "--config", str(config), "--name", "CU", "--text", "CU")[0] == 0
    assert stat.S_IMODE(config.stat().st_mode) == 0o640
    assert sorted(p.name for p in config.parent.iterdir()) == ["frames", config.name]


def _not_an_image(folder: Path) -> list[str]:
    (folder / "notes.png").write_text("not a picture")
    return ["--template", str(folder / "notes.png")]


REFUSALS = {  # extra options (or a change to the file) -> the one line that says why
    "duplicate name": (lambda f: ["--name", "A"], r"pois\[0\]\.name = 'A': a POI of that name exists already"),
    "missing template": (lambda f: ["--template", str(f / "nope.png")], r"nope\.png: template image not found"),
    "not an image": (_not_an_image, r"notes\.png: not an image"),
    "bad map pose": (lambda f: ["--map-pose", "1,2"], r"--map-pose '1,2': expected 3 comma-separated"),
    "yaw out of range": (lambda f: ["--map-pose", "1,2,400"], r"--map-pose: map_pose\.yaw_deg = 400\.0: out of range"),
    "negative height": (lambda f: ["--sign-height-m", "-1"], r"--sign-height-m = -1\.0: out of range"),
    "blank text": (lambda f: ["--text", " "], r"--text ' ': the sign's text is blank"),
}


@pytest.mark.parametrize("refusal", REFUSALS.values(), ids=REFUSALS.keys())
def test_refusals_are_one_line_exit_2_and_leave_the_file_as_it_was(config, capsys, refusal):
    extra, message = refusal
    assert gope(capsys, "poi", "add", "--config", str(config), "--name", "A", "--text", "A")[0] == 0
    before = config.read_bytes()
    code, out, err = gope(capsys, "poi", "add", "--config", str(config), "--name", "B", "--text", "B",
                          *extra(config.parent))
    assert code == 2 and out == ""
    assert re.search(message, one_error_line(err)), err
    assert config.read_bytes() == before


def test_a_config_that_does_not_load_is_refused_untouched(config, capsys):
    config.write_text(config.read_text().replace("planner:", "planer:"))
    before = config.read_bytes()
    code, _, err = gope(capsys, "poi", "add", "--config", str(config), "--name", "A", "--text", "A")
    assert code == 2 and "planer" in one_error_line(err)
    assert config.read_bytes() == before


# --- capture -------------------------------------------------------------------------------------------------------

class _Terminal(io.StringIO):
    """A user at a terminal who presses Enter whenever asked."""

    def isatty(self) -> bool:
        return True

    def readline(self, *_) -> str:
        return "\n"


def test_capture_saves_the_board_and_the_matcher_accepts_the_sign_with_it(config, capsys, monkeypatch,
                                                                          sign_in_view):
    monkeypatch.setattr("sys.stdin", _Terminal())
    assert gope(capsys, "poi", "add", "--config", str(config), "--name", "CU", "--text", "CU",
                "--sign-height-m", "0.6")[0] == 0
    before = config.read_text()
    code, out, err = gope(capsys, "poi", "capture", "--config", str(config), "--name", "CU", "--frames", "2",
                          "--json")
    assert code == 0, err
    report = json.loads(out)  # the prompt went to stderr
    assert err.count("press Enter") == 1 and "never drives the base" in err
    assert report["outcome"] == "captured" and report["templates"] == ["templates/cu/1.png", "templates/cu/2.png"]
    assert [f["sign_board"] for f in report["frames"]] == [True, True]
    folder = config.parent / "templates" / "cu"
    assert sorted(p.name for p in folder.iterdir()) == ["1.png", "2.png", "preview_1.png", "preview_2.png"]
    assert config.read_text() == before + '    templates:\n      - "templates/cu/1.png"\n      - "templates/cu/2.png"\n'

    cfg = load_robot_config(config)
    assert cfg.pois[0].templates == ("templates/cu/1.png", "templates/cu/2.png")
    spec = poi_specs_from_config(cfg)[0]["CU"]
    perception = make_perception(cfg, simulated=False)
    sighting = perception.observe(Frame(sign_in_view.image, camera_intrinsics(cfg), 0.0), spec)
    assert sighting.found and sighting.match.breakdown["features"] > 0.3
    # the templates are the board: its height over the text's makes the text's image height the sign's
    assert sighting.observation.height_ratio == pytest.approx(sign_in_view.sign_height_ratio, rel=0.05)

    code, out, err = gope(capsys, "poi", "capture", "--config", str(config), "--name", "CU", "--frames", "1",
                          "--yes")
    assert code == 0 and "press Enter" not in err
    assert "template templates/cu/3.png" in out  # a second capture adds to the first
    assert load_robot_config(config).pois[0].templates[-1] == "templates/cu/3.png"


def test_capture_of_a_sign_not_in_view_is_exit_1_and_one_line(tmp_path, capsys):
    config = replaying_config(tmp_path, cu_view(turn_deg=180).image)
    assert gope(capsys, "poi", "add", "--config", str(config), "--name", "CU", "--text", "CU")[0] == 0
    before = config.read_bytes()
    code, out, err = gope(capsys, "poi", "capture", "--config", str(config), "--name", "CU", "--frames", "1",
                          "--yes")
    assert code == 1
    assert "frame 1: sign not found" in out
    assert one_error_line(err).startswith("gope: poi capture failed: the sign of 'CU' (text 'CU') is in none of the "
                                          "1 frame(s)")
    assert config.read_bytes() == before and not (tmp_path / "templates").exists()


def test_capture_without_the_ocr_models_names_the_fetch_command(config, capsys, monkeypatch, tmp_path):
    assert gope(capsys, "poi", "add", "--config", str(config), "--name", "CU", "--text", "CU")[0] == 0
    monkeypatch.setenv("GOPE_MODEL_DIR", str(tmp_path / "no-models"))
    code, _, err = gope(capsys, "poi", "capture", "--config", str(config), "--name", "CU", "--yes")
    assert code == 2 and "`gope models fetch`" in one_error_line(err)


@pytest.mark.parametrize("args, message", [(["--name", "Nowhere"], "no POI of that name; known: none"),
                                           (["--name", "CU", "--frames", "0"], "--frames 0: expected at least 1")])
def test_capture_refusals_are_one_line(config, capsys, args, message):
    code, _, err = gope(capsys, "poi", "capture", "--config", str(config), *args)
    assert code == 2 and message in one_error_line(err)


def test_sign_crop_finds_a_bordered_board_and_keeps_the_text_of_a_wall():
    image = np.full((200, 300, 3), (60, 60, 60), np.uint8)  # a grey wall
    cv2.rectangle(image, (80, 60), (219, 139), (255, 255, 255), 2)  # the board's white border stroke
    cv2.rectangle(image, (82, 62), (217, 137), (140, 30, 110), cv2.FILLED)
    text = np.array([[120, 85], [180, 85], [180, 115], [120, 115]], np.float32)
    crop, rect, board = sign_crop(image, text)
    assert board and rect == (76, 56, 224, 144)  # the border inside, 6 px (0.2 text heights) round the colour
    assert crop.shape == (88, 148, 3)
    wall = np.full((200, 300, 3), (60, 60, 60), np.uint8)
    _, rect, board = sign_crop(wall, text)
    assert not board and rect == (114, 79, 187, 122)  # the text box and its margin
