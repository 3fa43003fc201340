"""The search's approach to a candidate (a sign read in part), on benchmark pairs of both shipped streets.

Paris Baguette from (12, 0, 60°) is half hidden by a tree: it is read "BAGUE", a candidate whose facade fit is
badly wrong; planning its viewpoint from that normal drove along the facade and the search never saw the sign
again. A straight closer look reads it. Grand Hotel from (25.5, 1.5, 67.5°) is the other case: the candidate
"HOTEL" is within the approach's standoff, no closer look is possible, and its doubtful normal is right enough.
Hugh Gimbap from (30, 4.8, 180°) is read at a grazing angle: closer looks keep it as oblique, so the last approach
allowed goes to the viewpoint its doubtful normal gives (two straight looks failed the pair).

The facade normals are fitted to stereo depth alone (`perception.vanishing_normals` off): with the vanishing
lines' rival the first two candidates are no longer doubtful (Paris Baguette then reaches its viewpoint from the
candidate's; Grand Hotel's 'HOTEL' is planned to, accurately, and is the hotel's other sign).
"""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from agent.app.dry_run import SimSetup, run_episode
from agent.app.eval.bench import select_variants
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, WORLD_DIR, load_robot_config
from mocks.world import load_world

pytestmark = pytest.mark.slow  # a whole episode each, ~15 s


def _episode(world: str, poi: str, start_deg: tuple[float, float, float], seed: int, tmp_path):
    variant = select_variants("exact", "stereo", False)[0]  # the benchmark's exact/stereo
    cfg = variant.robot_config(load_robot_config(DEFAULT_ROBOT_CONFIG))
    cfg = dataclasses.replace(cfg, perception=dataclasses.replace(cfg.perception, vanishing_normals=False))
    sim = SimSetup.build(cfg, load_world(WORLD_DIR / f"{world}.yaml"))
    x, y, yaw = start_deg
    result = run_episode(sim, poi=poi, start=(x, y, math.radians(yaw)), seed=seed, options=variant.options,
                         run_dir=tmp_path, record=False)
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    return result, [e["event"] for e in events]


def test_a_half_hidden_sign_is_approached_straight_not_from_its_doubtful_normal(tmp_path):
    result, events = _episode("kwanjeong_sim", "Paris Baguette", (12.0, 0.0, 60.0), 858, tmp_path)
    assert "approach" in events and "candidate_doubtful" in events
    assert result.outcome == "done", result.reason
    assert result.position_error_m < 1.0 and result.heading_error_deg < 15


def test_within_the_standoff_the_candidate_viewpoint_is_planned_anyway(tmp_path):
    result, events = _episode("arcade_sim", "Grand Hotel", (25.5, 1.5, 67.5), 3134, tmp_path)
    assert "approach" in events and "candidate_doubtful" not in events
    assert result.outcome == "done", result.reason
    assert result.position_error_m < 1.0 and result.heading_error_deg < 15


def test_the_last_approach_plans_from_the_doubtful_normal(tmp_path):
    result, events = _episode("kwanjeong_sim", "Hugh Gimbap", (30.0, 4.8, 180.0), 16928, tmp_path)
    assert events.count("approach") == 2 and events.count("candidate_doubtful") == 1
    assert result.outcome == "done", result.reason
    assert result.position_error_m < 1.0 and result.heading_error_deg < 15
