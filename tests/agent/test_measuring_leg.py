"""PLAN's measuring leg: a geometric depth source with no board height scales the sign by the ground line under it
only; the agent drives toward the sign first and takes the scale from how much it grew.

The real perception (geometric source), planner and executor on the mock base and camera in a small simulated
street; the truth is the mock base's own trajectory and the world file, never the agent's numbers.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from agent.app.dry_run import SimSetup, run_episode
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, load_robot_config
from mocks.camera_faults import FaultyCamera
from mocks.mock_camera import camera_world_pose
from mocks.world import load_world

TINY_WORLD = Path(__file__).resolve().parent.parent / "fixtures" / "tiny_street.yaml"
FACING_CU = (2.0, 1.0, math.radians(60))


@pytest.fixture(scope="module")
def sim() -> SimSetup:
    cfg = load_robot_config(DEFAULT_ROBOT_CONFIG).with_overrides(depth_source="geometric")
    return SimSetup.build(cfg, load_world(TINY_WORLD), board_heights=False)  # the signs were never measured


class Hardware:
    def __init__(self, freeze_after: int | None = None) -> None:
        self.freeze_after, self.base, self.camera = freeze_after, None, None

    def __call__(self, base, camera):
        self.base, self.camera = base, FaultyCamera(camera)
        if self.freeze_after is not None:
            self.camera.freeze_after(self.freeze_after)
        return self.camera


def _events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def _true_z_depth(sim: SimSetup, pose: tuple[float, float, float], poi: str) -> float:
    """The sign centre's depth along the camera's optical axis, from the world file and the true base pose."""
    cx, cy, _, cyaw = camera_world_pose(*pose, sim.cfg.camera.mount)
    sign = sim.world.sign(poi)
    return float(np.dot([sign.x_m - cx, sign.y_m - cy], [math.cos(cyaw), math.sin(cyaw)]))


def test_a_ground_only_scale_is_measured_over_a_leg_and_the_run_reaches_the_viewpoint(sim, tmp_path):
    hw = Hardware()
    result = run_episode(sim, poi="CU", start=FACING_CU, seed=0, hardware_hook=hw, run_dir=tmp_path, record=False)
    events = _events(tmp_path)
    kinds = [e["event"] for e in events]
    assert kinds.count("measuring_leg") == 1, "one leg per run"
    leg = next(e for e in events if e["event"] == "measuring_leg")
    assert 0 < leg["distance_m"] <= sim.cfg.agent.parallax_leg_m
    measured = next(e for e in events if e["event"] in ("scale_measured", "scale_unmeasured"))
    assert measured["event"] == "scale_measured", measured["message"]
    # the base stood still after the leg: its last true pose before the event is where the sign was measured from
    pose = [p for p in hw.base.trajectory if p[0] <= measured["t_s"]][-1][1:]
    truth = _true_z_depth(sim, pose, "CU")
    assert abs(measured["z_m"] - truth) <= 3 * measured["sigma_m"] + 0.05, (measured["z_m"], truth)
    assert result.outcome == "done", result.reason
    assert result.position_error_m < 0.5 and result.heading_error_deg < 5
    assert result.measuring_legs == 1


def test_a_sign_that_never_grows_fails_with_that_reason_and_is_not_driven_past(sim, tmp_path):
    hw = Hardware(freeze_after=1)  # every frame after the first is the first: the sign never grows
    result = run_episode(sim, poi="CU", start=FACING_CU, seed=0, hardware_hook=hw, run_dir=tmp_path, record=False)
    assert result.outcome == "failed"
    assert "did not grow" in result.reason
    x, y, _ = hw.base.true_pose()
    assert math.hypot(x - FACING_CU[0], y - FACING_CU[1]) <= sim.cfg.agent.parallax_leg_m + 0.01  # the leg only
    start_depth = _true_z_depth(sim, FACING_CU, "CU")
    assert _true_z_depth(sim, hw.base.true_pose(), "CU") > start_depth - sim.cfg.agent.parallax_leg_m - 0.01
    _, left, right = hw.base.commands[-1]
    assert (left, right) == (0.0, 0.0)


def test_a_sign_with_its_board_height_needs_no_leg(tmp_path):
    cfg = load_robot_config(DEFAULT_ROBOT_CONFIG).with_overrides(depth_source="geometric")
    with_height = SimSetup.build(cfg, load_world(TINY_WORLD))
    result = run_episode(with_height, poi="CU", start=FACING_CU, seed=0, run_dir=tmp_path, record=False)
    assert "measuring_leg" not in [e["event"] for e in _events(tmp_path)]
    assert result.outcome == "done", result.reason
    assert result.measuring_legs == 0


def test_a_run_with_a_measuring_leg_replays_its_observations_and_plans(tmp_path):
    from agent.app.dry_run import dry_run
    from agent.app.replay import replay

    result = dry_run(config_path=DEFAULT_ROBOT_CONFIG, world_path=TINY_WORLD, poi="CU", start=(2.0, 1.0, 60.0),
                     depth="geometric", method=None, seed=0, out_dir=tmp_path, echo=None, board_heights=False)
    assert result.outcome == "done", result.reason
    run_dir = Path(result.run_dir)
    assert "scale_measured" in [e["event"] for e in _events(run_dir)]
    out = replay(run_dir, config_path=None, world_path=TINY_WORLD)
    assert out["identical"] == out["replayed"] and out["plans_identical"] == out["plans"] >= 1


def test_a_board_height_the_image_contradicts_is_disputed_and_the_leg_measures_the_scale(tmp_path):
    """A board measured 40 % too small says the sign is 40 % nearer than it is; no line under it agrees, so the scale
    is disputed: the nearer depth (the board's) bounds a measuring leg, and the leg's own measurement takes the run
    to the viewpoint (never a drive on the wrong scale)."""
    cfg = load_robot_config(DEFAULT_ROBOT_CONFIG).with_overrides(depth_source="geometric")
    sim = SimSetup.build(cfg, load_world(TINY_WORLD))
    wrong = dataclasses.replace(sim.pois["CU"], sign_height_m=0.6 * sim.world.sign("CU").height_m)
    sim = dataclasses.replace(sim, pois={**sim.pois, "CU": wrong})
    result = run_episode(sim, poi="CU", start=FACING_CU, seed=0, run_dir=tmp_path, record=False)
    events = _events(tmp_path)
    leg = next(e for e in events if e["event"] == "measuring_leg")
    assert "disagree" in leg["message"]
    truth = _true_z_depth(sim, FACING_CU, "CU")
    assert leg["z_board_m"] == pytest.approx(0.6 * truth, rel=0.1)
    assert next(e for e in events if e["event"] in ("scale_measured", "scale_unmeasured"))["event"] == "scale_measured"
    assert result.outcome == "done", result.reason
    assert result.position_error_m < 0.5 and result.heading_error_deg < 5
