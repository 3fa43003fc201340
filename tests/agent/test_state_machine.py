"""The agent's state machine, end to end on the mock base and camera in a small simulated street.

Every test runs the real perception, planner and executor; only the hardware is simulated, and faults are injected
into the hardware (the mock base, a faulty camera), never into our own logic. Every way out must leave the base
commanded to zero.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
import yaml

from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config
from agent.app.dry_run import SimSetup, run_episode
from agent.state_machine import AgentOptions
from mocks.camera_faults import FaultyCamera
from mocks.world import load_world

TINY_WORLD = Path(__file__).resolve().parent.parent / "fixtures" / "tiny_street.yaml"
FACING_CU = (2.0, 1.0, math.radians(60))  # CU is in view, near the image centre
FACING_AWAY = (2.0, 1.0, -math.pi / 2)  # CU is behind the robot


@pytest.fixture(scope="module")
def sim() -> SimSetup:
    return SimSetup.build(load_robot_config(DEFAULT_ROBOT_CONFIG), load_world(TINY_WORLD))


class Hardware:
    """Captures the mock base and camera of a run, and injects the test's faults."""

    def __init__(self, inject=None) -> None:
        self.inject = inject
        self.base = None
        self.camera = None

    def __call__(self, base, camera):
        self.base, self.camera = base, FaultyCamera(camera)
        if self.inject:
            self.inject(self.base, self.camera)
        return self.camera

    def assert_stopped(self) -> None:
        _, left, right = self.base.commands[-1]
        assert (left, right) == (0.0, 0.0), self.base.commands[-3:]


def _run(sim, start, hw, tmp_path=None, **kw):
    return run_episode(sim, poi="CU", start=start, seed=kw.pop("seed", 0), hardware_hook=hw, run_dir=tmp_path, **kw)


def test_reaches_the_viewpoint_through_every_state(sim, tmp_path):
    hw = Hardware()
    result = _run(sim, FACING_CU, hw, tmp_path)
    assert result.outcome == "done", result.reason
    assert result.collision is None
    assert result.states == ["lost", "search", "centralize", "plan", "execute", "verify", "done"]
    assert result.position_error_m < 0.5 and result.heading_error_deg < 5
    assert result.poi_matched and result.relocalisation_error_m < 0.3
    hw.assert_stopped()
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    transitions = [(e["source"], e["target"]) for e in events if e["event"] == "transition"]
    assert transitions == list(zip(result.states, result.states[1:]))
    assert events[-1]["event"] == "safe_stop" and events[-1]["outcome"] == "done"
    for name in ("start.png", "centred.png", "final.png", "map.png", "result.json"):
        assert (tmp_path / name).stat().st_size > 1000, name


def test_search_rotates_in_steps_until_the_poi_is_in_view(sim):
    hw = Hardware()
    result = _run(sim, FACING_AWAY, hw)
    assert result.outcome == "done", result.reason
    rotations = [p for e in result.executions for p in e["primitives"]]
    assert rotations, "the path was executed"
    # Each search step is one 30° rotation (config agent.search_step_deg); at least three to turn around.
    assert result.states[:3] == ["lost", "search", "centralize"]
    hw.assert_stopped()


@pytest.mark.parametrize("thorough", [False, pytest.param(True, marks=pytest.mark.slow)])  # 20 s: every scale
def test_search_finding_nothing_fails_after_a_full_turn(sim, thorough, tmp_path):
    cfg = _with_config(sim, agent=dataclasses.replace(sim.cfg.agent, thorough_search=thorough))
    hw = Hardware(lambda base, camera: camera.blackout_after(0))
    result = _run(cfg, FACING_CU, hw, tmp_path)
    assert result.outcome == "failed"
    assert "not found after a full turn (12 views)" in result.reason
    turns = 2 if thorough else 1  # the thorough turn looks again at every scale over the whole frame
    assert result.states == ["lost"] + ["search"] * turns + ["failed"]
    assert hw.camera.reads == 12 * turns
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert sum(e["event"] == "thorough" for e in events) == (1 if thorough else 0)
    # Eleven 30° steps a turn: the robot turned 330° (twice: 660°) and stopped.
    turned = math.degrees(hw.base.true_pose()[2] - FACING_CU[2]) % 360
    assert abs(turned - (330 * turns) % 360) < 3
    hw.assert_stopped()


@pytest.mark.slow  # 20 s of searching
def test_poi_lost_after_centring_goes_back_to_search(sim):
    hw = Hardware(lambda base, camera: camera.blackout_after(1))  # the first view sees CU, later ones nothing
    result = _run(sim, FACING_CU, hw)
    assert result.states[:4] == ["lost", "search", "centralize", "search"]
    assert result.outcome == "failed" and "not found" in result.reason
    hw.assert_stopped()


def test_after_losing_the_poi_to_centring_the_next_find_plans_from_the_off_centre_view(sim, tmp_path):
    hw = Hardware(lambda base, camera: camera.blackout_after(1, until=2))  # only the view after centring is dark
    result = _run(sim, FACING_CU, hw, tmp_path)
    assert result.states[:6] == ["lost", "search", "centralize", "search", "centralize", "plan"]
    assert result.outcome == "done", result.reason
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert any("centring skipped" in e.get("message", "") for e in events)
    hw.assert_stopped()


@pytest.fixture(scope="module")
def sloppy_sim(sim) -> SimSetup:
    """Wheels 8 % off their nominal radius (a badly calibrated robot): odometry says the path was driven, the
    camera says the view is wrong."""
    cfg = sim.cfg
    return _with_config(sim, base=dataclasses.replace(
        cfg.base, sim=dataclasses.replace(cfg.base.sim, wheel_radius_error=0.08)))


def _with_config(sim: SimSetup, **sections) -> SimSetup:
    """The same street and robot with some config sections replaced (the config keeps naming its file)."""
    cfg = dataclasses.replace(sim.cfg, **sections)
    object.__setattr__(cfg, "source", sim.cfg.source)
    return dataclasses.replace(sim, cfg=cfg)


def test_verify_replans_when_the_drive_goes_wrong(sloppy_sim):
    hw = Hardware()
    result = _run(sloppy_sim, FACING_CU, hw, seed=5)
    assert result.states.count("plan") >= 2, result.states
    assert "verify" in result.states[:result.states.index("plan", 4)]
    assert result.outcome == "done", result.reason
    assert len(result.commands) >= 2
    hw.assert_stopped()


def test_a_plan_longer_than_the_drive_limit_ends_the_run_without_moving_off(sim):
    capped = _with_config(sim, executor=dataclasses.replace(sim.cfg.executor, max_drive_m=0.5))
    hw = Hardware()
    result = _run(capped, FACING_CU, hw)
    assert result.outcome == "failed" and result.states[-2:] == ["execute", "failed"], result.states
    assert "execution fault (limit)" in result.reason and "executor.max_drive_m (0.5 m)" in result.reason
    assert result.commands[0]["distance_m"] > 0.5
    hw.assert_stopped()


def test_a_doubtful_normal_is_measured_again_from_the_line_of_sight(sim, tmp_path):
    doubting = _with_config(sim, agent=dataclasses.replace(sim.cfg.agent, doubtful_normal_confidence=1.0))
    hw = Hardware()
    result = _run(doubting, FACING_CU, hw, tmp_path)
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert sum(e["event"] == "doubtful_normal" for e in events) == 1
    leg, *rest = result.commands
    assert abs(leg["turn1_deg"] + leg["turn2_deg"]) < 1.0 and leg["distance_m"] >= 1.0  # straight at the sign
    assert rest, "the viewpoint is planned again from the end of the leg"
    assert result.outcome == "done", result.reason
    assert result.position_error_m < 0.5 and result.heading_error_deg < 5
    hw.assert_stopped()
    plain = _run(sim, FACING_CU, Hardware())
    assert plain.commands[0]["distance_m"] != pytest.approx(leg["distance_m"], abs=0.05)


def test_refinement_off_reports_the_unverified_view(sloppy_sim):
    hw = Hardware()
    result = _run(sloppy_sim, FACING_CU, hw, seed=5, options=AgentOptions(refine=False))
    assert result.states[-2:] == ["verify", "failed"]
    assert "view not verified" in result.reason
    hw.assert_stopped()


@pytest.mark.parametrize("fault", ["stalled_wheel", "encoder_dropout"])
def test_an_executor_fault_ends_failed_with_the_base_stopped(sim, fault):
    hw = Hardware(lambda base, camera: base.inject_fault(fault, wheel="left"))
    result = _run(sim, FACING_CU, hw)
    assert result.outcome == "failed"
    assert result.reason.startswith("execution fault (stall)"), result.reason
    hw.assert_stopped()


def test_ctrl_c_mid_run_stops_the_base_and_propagates(sim, tmp_path):
    hw = Hardware(lambda base, camera: camera.raise_after(2, KeyboardInterrupt()))
    with pytest.raises(KeyboardInterrupt):
        _run(sim, FACING_CU, hw, tmp_path)
    hw.assert_stopped()
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "safe_stop"
    assert any(e.get("target") == "failed" for e in events)


def test_an_unexpected_error_ends_failed_with_the_base_stopped_and_its_traceback_logged(sim, tmp_path):
    hw = Hardware(lambda base, camera: camera.raise_after(1, OSError("camera cable pulled")))
    result = _run(sim, FACING_CU, hw, tmp_path)
    assert result.outcome == "failed" and result.reason == "OSError: camera cable pulled"
    hw.assert_stopped()
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "safe_stop" and events[-1]["outcome"] == "failed"
    assert any(e["event"] == "error" and "OSError: camera cable pulled" in e["traceback"] for e in events)


def test_a_safe_stop_that_fails_is_logged_last_and_never_raises(sim, tmp_path):
    def port_gone(base, camera):
        camera.raise_after(1, OSError("the serial port vanished"))
        base.stop = lambda: (_ for _ in ()).throw(OSError("the serial port vanished"))  # as a dead link does
        base.close = lambda: None  # and a driver's close after a reported fault is quiet
        return camera
    result = _run(sim, FACING_CU, Hardware(port_gone), tmp_path)
    assert result.outcome == "failed"
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert events[-1]["event"] == "safe_stop_failed" and "vanished" in events[-1]["reason"]


def test_unknown_target_fails_in_lost(sim):
    hw = Hardware()
    result = run_episode(sim, poi="Nowhere", start=FACING_CU, seed=0, hardware_hook=hw)
    assert result.states == ["lost", "failed"] and "unknown POI 'Nowhere'" in result.reason
    hw.assert_stopped()


def test_nearest_poi_is_chosen_when_none_is_named(sim):
    result = run_episode(sim, poi=None, start=FACING_CU, seed=0)
    assert result.poi == "CU" and result.outcome == "done", result.reason


@pytest.mark.parametrize("facade_deg, bearing_deg", [(0, 0), (10, 0), (-25, 5), (30, -20)])
def test_off_normal_angle_is_the_viewing_angle(facade_deg, bearing_deg):
    # Independent construction: the sign at bearing b; the facade normal (towards the camera) turned facade_deg
    # from the reversed line of sight. Either sign of the normal must give the same answer.
    from agent.geometry import PoiObservation
    from agent.state_machine import _off_normal_rad

    b = math.radians(bearing_deg)
    back = b + math.pi + math.radians(facade_deg)
    for sign in (1, -1):
        obs = PoiObservation(b, 6.0, (sign * math.cos(back), sign * math.sin(back)), 0.1, None)
        assert math.degrees(_off_normal_rad(obs)) == pytest.approx(facade_deg, abs=1e-9)


@pytest.mark.parametrize("turn_deg, moved_deg", [(0, 0), (30, 0), (-25, 12), (40, -70), (10, 89)])
def test_a_normal_seen_again_after_a_turn_has_moved_by_the_misfit_only(turn_deg, moved_deg):
    # The facade stays put: turning the camera by t turns its normal by -t in the camera frame; whatever else
    # it moved is the measurement's disagreement, 0-90° whichever way each normal points.
    from agent.geometry import PoiObservation
    from agent.state_machine import _normal_change_rad

    before_deg = 160.0
    after_deg = before_deg - turn_deg + moved_deg
    for flip in (1, -1):
        before = PoiObservation(0.1, 8.0, (math.cos(math.radians(before_deg)), math.sin(math.radians(before_deg))),
                                0.1)
        after = PoiObservation(0.0, 8.0, (flip * math.cos(math.radians(after_deg)),
                                          flip * math.sin(math.radians(after_deg))), 0.1)
        change = math.degrees(_normal_change_rad(before, after, math.radians(turn_deg)))
        assert change == pytest.approx(abs(moved_deg), abs=1e-9)


def _lookalike_world(tmp_path: Path, gs25_is_poi: bool):
    """The tiny street plus a POI "GS25 SHOP" too small to read; the visible GS25 sign reads half like it."""
    spec = yaml.safe_load(TINY_WORLD.read_text())
    for sign in spec["signs"]:
        if sign["text"] == "GS25":
            sign["poi"] = gs25_is_poi
    spec["signs"].append({"name": "GS25 SHOP", "text": "GS25 SHOP", "facade": "right_shop", "along_m": 10.0,
                          "center_height_m": 2.6, "width_m": 0.3, "height_m": 0.06, "background_bgr": [200, 120, 20],
                          "text_bgr": [255, 255, 255], "font": "FONT_HERSHEY_DUPLEX", "poi": True})
    path = tmp_path / f"lookalike-{gs25_is_poi}.yaml"
    path.write_text(yaml.safe_dump(spec))
    return SimSetup.build(load_robot_config(DEFAULT_ROBOT_CONFIG), load_world(path))


def test_a_drive_through_an_obstacle_is_reported_where_it_happened(tmp_path):
    """The mock base has no collisions; the result still says that the true path ran into something, and the map
    marks it. A low kerb block (below the camera's view of the sign) sits on the straight line to CU's viewpoint."""
    spec = yaml.safe_load(TINY_WORLD.read_text())
    spec["occluders"] = [{"name": "kerb block", "shape": "box", "center": [4.8, 2.6], "length_m": 0.8,
                          "width_m": 0.8, "z_max_m": 0.3, "texture": "concrete"}]
    path = tmp_path / "kerb.yaml"
    path.write_text(yaml.safe_dump(spec))
    kerb_sim = SimSetup.build(load_robot_config(DEFAULT_ROBOT_CONFIG), load_world(path))
    hw = Hardware()
    result = _run(kerb_sim, FACING_CU, hw, tmp_path / "run")
    hit = result.collision
    assert hit is not None and hit["obstacle"] == "kerb block", result.commands
    corner_reach = 0.4 * math.sqrt(2) + kerb_sim.cfg.base.wheel_separation_m / 2  # farthest a touching centre lies
    assert math.hypot(hit["x"] - 4.8, hit["y"] - 2.6) <= corner_reach + 0.02
    assert json.loads((tmp_path / "run" / "result.json").read_text())["collision"] == hit
    assert (tmp_path / "run" / "map.png").exists()


@pytest.mark.parametrize("gs25_is_poi", [pytest.param(False, marks=pytest.mark.slow), True])
def test_a_sign_that_reads_as_another_poi_is_not_approached(tmp_path, gs25_is_poi):
    """Looking for "GS25 SHOP", the GS25 sign is the best read; when GS25 is itself a known POI it is that POI's
    sign, so the agent does not drive to it. The control, GS25 unknown: its sign reads as the POI's distinctive
    word (SHOP is a common sign word and weighs little), so the agent takes it for the POI."""
    start = (0.0, 2.0, math.radians(110))  # the GS25 sign in view
    result = run_episode(_lookalike_world(tmp_path, gs25_is_poi), poi="GS25 SHOP", start=start, seed=0,
                         run_dir=tmp_path / "run")
    events = [json.loads(line) for line in (tmp_path / "run" / "events.jsonl").read_text().splitlines()]
    approached = [e["candidate"] for e in events if e["event"] == "approach"]
    if gs25_is_poi:
        assert result.outcome == "failed" and "not found" in result.reason
        assert approached == []
    else:
        taken = [e["message"] for e in events if e["event"] == "found"]  # what SEARCH took for the POI
        assert taken and all("('GS25'," in m for m in taken)


@pytest.mark.parametrize("offset, turn_deg, facade_deg", [
    ((0.0, 0.0), 0.0, 0.0), ((0.6, 0.0), 0.0, 30.0), ((0.0, -0.8), 4.0, -20.0), ((-1.5, 1.0), -12.0, 45.0)])
def test_the_remaining_error_is_the_way_left_to_the_viewpoint(offset, turn_deg, facade_deg):
    # Independent construction in a world frame: a sign 0.6 m tall at the origin facing facade_deg, its viewpoint
    # where it fills the optimal share of a 480 px image (fy 457 px), a camera `offset` from there, turned turn_deg
    # from facing the sign. The look is the camera's projection of the sign.
    from agent.geometry import PoiObservation
    from agent.state_machine import remaining_error

    fy, rows, height, ratio = 457.0, 480, 0.6, 0.10
    n = math.radians(facade_deg)
    standoff = fy * height / (ratio * rows)
    vx, vy = standoff * math.cos(n), standoff * math.sin(n)
    cx, cy, yaw = vx + offset[0], vy + offset[1], n + math.pi + math.radians(turn_deg)
    px, py = -cx, -cy  # the sign from the camera, world axes ...
    x, y = math.cos(yaw) * px + math.sin(yaw) * py, -math.sin(yaw) * px + math.cos(yaw) * py  # ... camera axes
    normal = (math.cos(n - yaw), math.sin(n - yaw))
    obs = PoiObservation(math.atan2(y, x), x, normal, fy * height / x / rows)
    metres, degrees = remaining_error(obs, ratio)
    assert metres == pytest.approx(math.hypot(*offset), abs=1e-6)
    assert degrees == pytest.approx(abs(turn_deg), abs=1e-6)


def test_done_needs_the_final_views_own_estimate_within_tolerance(sim, tmp_path):
    strict = _with_config(sim, agent=dataclasses.replace(sim.cfg.agent, done_tolerance_m=0.01, max_replans=0))
    hw = Hardware()
    result = _run(strict, FACING_CU, hw, tmp_path)
    assert result.outcome == "failed" and "this view puts the viewpoint" in result.reason, result.reason
    assert result.estimated_error_m > 0.01
    hw.assert_stopped()


def test_out_of_replans_a_view_the_estimate_puts_there_is_done(sim, tmp_path):
    # View checks no view meets (a 0.1 % height ratio), no re-plan left: the estimate alone decides, and says why.
    picky = _with_config(sim, agent=dataclasses.replace(sim.cfg.agent, verify_ratio_tolerance=0.001, max_replans=0))
    result = _run(picky, FACING_CU, Hardware(), tmp_path)
    assert result.outcome == "done", result.reason
    assert result.estimated_error_m <= 1.0 and result.estimated_heading_error_deg <= 15.0
    assert result.position_error_m <= 1.0, "the estimate said within 1 m; the truth agrees"
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    verified = next(e for e in events if e["event"] == "verified")
    assert any("height ratio" in p for p in verified["problems"]) and verified["remaining_m"] <= 1.0
