"""The perception evaluation: its metrics on hand-made records, its ground truth against the world's geometry, and
a view showing only distractor signs (confusable with two POIs) that must produce no accept."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.kernel.config_error import ConfigError

from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, load_robot_config
from agent.app.eval.perception_eval import (MIN_LEGIBLE_HEIGHT_PX, View, ViewEvaluator, owner_sign, poi_stats,
                                   sample_views, summarise)
from mocks.world import load_world


def _record(poi, visible, height_px, found, matched, obs=None, on_sign=None, depth="sim"):
    truth = {"visible_fraction": visible, "box_height_px": height_px, "bearing_rad": 0.0, "z_depth_m": 10.0,
             "normal": [1.0, 0.0], "height_ratio": 0.1, "view_angle_deg": 20.0}
    return {"poi": poi, "depth": depth, "truth": truth, "found": found, "matched_sign": matched,
            "observation": obs, "poi_sign_best": on_sign, "latency_ms": 100.0}


def test_rates_and_errors_on_hand_made_records():
    tilt = math.radians(2.0)
    records = [
        # legible, accepted on its own sign; the normal is reported flipped and 2 degrees off
        _record("A", 1.0, 30, True, "A", {"bearing_rad": 0.01, "z_depth_m": 10.5,
                                          "normal": [-math.cos(tilt), -math.sin(tilt)], "height_ratio": 0.11}),
        _record("A", 0.8, 20, False, None, on_sign={"text": "A?", "score": 0.4}),  # legible, read, scored low
        _record("A", 1.0, 50, False, None),                 # legible, not detected
        _record("A", 0.9, 8, True, "A", {"bearing_rad": -0.02, "z_depth_m": 9.0, "normal": [1.0, 0.0],
                                         "height_ratio": 0.1}),  # too small to count as legible, still found
        _record("A", 0.0, None, True, "B"),                 # not in view, another POI accepted
        _record("A", 0.3, 15, True, None),                  # barely visible, a box on no sign accepted
        _record("B", 1.0, 40, False, None),
    ]
    a = poi_stats(records[:6])
    assert (a["recall_legible"]["hits"], a["recall_legible"]["of"]) == (1, 3)
    assert a["recall_visible"]["rate"] == pytest.approx(2 / 4)
    assert a["wrong_accept"]["rate"] == pytest.approx(2 / 6)
    assert a["legible_misses"] == {"read, scored below": 1, "not detected": 1}
    assert a["below_threshold_median_score"] == pytest.approx(0.4)
    assert a["wrong_accepted_as"] == {"B": 1, "(no sign)": 1}
    assert a["wrong_accept_while_poi_visible"] == 1
    assert (a["correct_accepts"], a["correct_not_legible"], a["unmeasured"]) == (2, 1, 0)
    bearing = a["errors"]["bearing_deg"]
    assert bearing["n"] == 2
    assert bearing["median"] == pytest.approx((math.degrees(0.01) + math.degrees(0.02)) / 2)
    assert bearing["bias"] == pytest.approx((math.degrees(0.01) - math.degrees(0.02)) / 2)
    assert a["errors"]["normal_deg"]["median"] == pytest.approx(1.0)  # |2| and |0| degrees
    assert a["errors"]["z_rel"]["median"] == pytest.approx(0.075)     # |+0.05| and |-0.10|
    assert a["errors"]["ratio_rel"]["median"] == pytest.approx(0.05)  # |+0.10| and 0

    summary = summarise(records)["depths"]["sim"]
    assert list(summary["pois"]) == ["A", "B"]
    assert summary["pooled"]["wrong_accept"]["of"] == 7
    assert summary["pooled"]["recall_legible"]["of"] == 4


def test_owner_is_the_sign_with_the_largest_overlap():
    signs = [("left", (0, 0, 10, 10)), ("right", (8, 0, 30, 10))]
    assert owner_sign([5.0, 2.0, 20.0, 8.0], signs) == "right"
    assert owner_sign([2.0, 2.0, 9.0, 8.0], signs) == "left"
    assert owner_sign([40.0, 0.0, 50.0, 10.0], signs) is None


def test_sample_is_seeded_and_distinct():
    nodes, headings = [(0.0, 0.0), (1.2, 0.0), (2.4, 0.0)], [0.0, math.pi / 2]
    first, again = sample_views(nodes, headings, 5, seed=3), sample_views(nodes, headings, 5, seed=3)
    assert first == again
    assert len({(v.node, v.heading) for v in first}) == 5
    assert all(v.base_pose == (*nodes[v.node], headings[v.heading]) for v in first)
    with pytest.raises(ConfigError, match="--views"):
        sample_views(nodes, headings, 7, seed=0)


@pytest.fixture(scope="module")
def evaluator():
    return ViewEvaluator(load_robot_config(DEFAULT_ROBOT_CONFIG), load_world(DEFAULT_WORLD))


def test_distractor_only_view_produces_no_accept(evaluator):
    # From the store-side row looking back at the library side: PARIS CROISSANT (beside Paris Baguette) and
    # GIMBAP HEAVEN (beside Hugh Gimbap) are in view, no POI is.
    view = View(node=289, heading=8, base_pose=(30.0, 7.2, math.radians(240)), noise_seed=5)
    _, render = evaluator.frame(view, "sim")
    seen = {s.name: s for s in render.signs}
    assert not any(s.is_poi for s in render.signs)
    for name in ("Paris Croissant", "Gimbap Heaven"):
        assert seen[name].visible_fraction > 0.9 and seen[name].box[3] - seen[name].box[1] >= MIN_LEGIBLE_HEIGHT_PX

    records = evaluator.evaluate(view, ("sim",))
    assert len(records) == len(evaluator.sim.pois)
    assert [r["found"] for r in records] == [False] * len(records)
    pooled = summarise(records)["depths"]["sim"]["pooled"]
    assert (pooled["wrong_accept"]["hits"], pooled["recall_visible"]["of"]) == (0, 0)


def test_truth_and_errors_against_the_world_geometry(evaluator):
    view = View(node=149, heading=3, base_pose=(20.4, 3.6, math.radians(90)), noise_seed=7)
    records = evaluator.evaluate(view, ("sim", "stereo"))
    cfg, k = evaluator.sim.cfg, evaluator.sim.intrinsics
    sign = evaluator.sim.world.sign("Lotteria")
    # the camera: base pose composed with the mount (ahead of the axle, facing the base's way)
    yaw = view.base_pose[2] + cfg.camera.mount.yaw_rad
    cam = np.array(view.base_pose[:2]) + cfg.camera.mount.x_m * np.array([math.cos(yaw), math.sin(yaw)])
    rel = np.array([sign.x_m, sign.y_m]) - cam
    forward = rel @ [math.cos(yaw), math.sin(yaw)]
    lateral = rel @ [-math.sin(yaw), math.cos(yaw)]
    bearing = math.atan2(lateral, forward)
    normal_yaw = sign.normal_yaw_rad - yaw
    ratio = k.fy * sign.height_m / forward / k.height
    # angle between the facade normal and the way back to the camera, both in the camera frame
    view_angle = math.degrees(math.acos((-forward * math.cos(normal_yaw) - lateral * math.sin(normal_yaw))
                                        / math.hypot(forward, lateral)))

    for depth in ("sim", "stereo"):
        lotteria = next(r for r in records if r["depth"] == depth and r["poi"] == "Lotteria")
        t = lotteria["truth"]
        assert t["bearing_rad"] == pytest.approx(bearing, abs=1e-6)
        assert t["z_depth_m"] == pytest.approx(forward, rel=1e-6)
        assert t["normal"] == pytest.approx([math.cos(normal_yaw), math.sin(normal_yaw)], abs=1e-9)
        assert t["height_ratio"] == pytest.approx(ratio, rel=1e-6)
        assert t["view_angle_deg"] == pytest.approx(view_angle, abs=1e-6)
        assert lotteria["found"] and lotteria["matched_sign"] == "Lotteria"

        stats = summarise(records)["depths"][depth]["pois"]["Lotteria"]
        assert stats["recall_legible"]["hits"] == stats["recall_legible"]["of"] == 1
        o = lotteria["observation"]
        assert stats["errors"]["bearing_deg"]["median"] == pytest.approx(abs(math.degrees(o["bearing_rad"] - bearing)))
        assert stats["errors"]["z_rel"]["median"] == pytest.approx(abs(o["z_depth_m"] / forward - 1.0))
        assert stats["errors"]["bearing_deg"]["median"] < 3.0 and stats["errors"]["z_rel"]["median"] < 0.1
