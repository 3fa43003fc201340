"""The viewpoint benchmark: metrics from per-pair results, variant selection, the test-set sample, and a small
seeded run whose report is recomputed here from its per-pair results."""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import cv2
import numpy as np
import pytest

from agent.app.eval.bench import Candidates, ViewCache, run_viewpoint_bench, select_pairs, select_variants
from agent.app.sim_starts import boxes_overlap
from agent.app.eval.bench_report import (PAPER_CRITERION, STRICT_CRITERION, by_start, collisions, failure_reasons,
                                         outcome_truth, reached, summarise, template_matched)
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, load_robot_config
from mocks.world import load_world


def _result(poi: str, pos: float | None, head: float | None, score: float | None = 0.9,
            outcome: str = "done", reason: str = "", reloc: float | None = None) -> dict:
    return {"poi": poi, "position_error_m": pos, "heading_error_deg": head, "final_score": score,
            "outcome": outcome, "reason": reason, "relocalisation_error_m": reloc}


# --- metrics on hand-made results -------------------------------------------------------------------------------

@pytest.mark.parametrize("pos, head, paper, strict", [
    (5.0, 60.0, True, False),       # exactly on the paper's tolerances: within (inclusive)
    (5.0001, 10.0, False, False),
    (4.0, 60.01, False, False),
    (1.0, 15.0, True, True),        # exactly on the strict tolerances
    (0.3, 15.2, True, False),
    (None, None, False, False),     # a crashed episode has no errors: not reached
])
def test_criteria_are_inclusive_and_need_both_position_and_heading(pos, head, paper, strict):
    r = _result("A", pos, head)
    assert reached(r, PAPER_CRITERION) is paper
    assert reached(r, STRICT_CRITERION) is strict


@pytest.mark.parametrize("score, matched", [(0.5, True), (0.4999, False), (0.97, True), (None, False)])
def test_template_match_needs_a_score_of_half(score, matched):
    assert template_matched(_result("A", 1.0, 1.0, score)) is matched


def test_summary_means_per_poi_accuracies_and_pools_all_pairs():
    results = [
        _result("A", 0.5, 5.0, 0.9, reloc=0.2),    # paper yes, strict yes, template yes
        _result("A", 3.0, 20.0, 0.4, reloc=0.4),   # paper yes, strict no,  template no
        _result("A", 7.0, 5.0, None, "failed", "off centre by +14.4°"),  # nothing
        _result("B", 0.9, 14.0, 0.6),              # all yes
    ]
    s = summarise(results, ["A", "B", "C"])
    assert s["pair_count"] == 4
    assert s["per_poi"]["A"]["pair_count"] == 3
    assert s["per_poi"]["A"]["distance_accuracy_paper"] == pytest.approx(200 / 3)
    assert s["per_poi"]["A"]["distance_accuracy_strict"] == pytest.approx(100 / 3)
    assert s["per_poi"]["A"]["template_accuracy"] == pytest.approx(100 / 3)
    assert s["per_poi"]["B"]["distance_accuracy_paper"] == 100.0
    assert s["per_poi"]["C"] == {"pair_count": 0, "distance_accuracy_paper": None,
                                 "distance_accuracy_strict": None, "template_accuracy": None}
    # mean over the POIs that have pairs (A and B), pooled over the four pairs
    assert s["distance_accuracy_paper"] == pytest.approx((200 / 3 + 100) / 2)
    assert s["distance_accuracy_paper_pooled"] == pytest.approx(75.0)
    assert s["distance_accuracy_strict"] == pytest.approx((100 / 3 + 100) / 2)
    assert s["distance_accuracy_strict_pooled"] == pytest.approx(50.0)
    assert s["template_accuracy_pooled"] == pytest.approx(50.0)
    assert s["median_position_error_m"] == pytest.approx(1.95)
    assert s["median_heading_error_deg"] == pytest.approx(9.5)
    assert s["median_relocalisation_error_m"] == pytest.approx(0.3)
    assert s["outcomes"] == {"done": 3, "failed": 1}
    assert s["failure_reasons"] == [{"reason": "failed: off centre by #°", "pairs": 1}]


def test_failure_reasons_group_by_outcome_and_masked_reason():
    results = [_result("A", 9.0, 1.0, outcome="failed", reason="lost after 2 re-plan(s)"),
               _result("A", 8.0, 1.0, outcome="failed", reason="lost after 1 re-plan(s)"),
               _result("Lotteria", 12.0, 1.0, outcome="failed", reason="Lotteria not found after a full turn"),
               _result("CU", 12.0, 1.0, outcome="failed", reason="CU not found after a full turn"),
               _result("A", 6.0, 1.0, outcome="done"),
               _result("A", 1.0, 1.0, outcome="done")]
    assert failure_reasons(results) == [{"reason": "failed: lost after # re-plan(s)", "pairs": 2},
                                        {"reason": "failed: POI not found after a full turn", "pairs": 2},
                                        {"reason": "done", "pairs": 1}]


def test_collisions_count_pairs_that_touched_an_obstacle_and_how_many_still_reached():
    wall = {"obstacle": "cu_front", "t_s": 3.0, "x": 1.0, "y": 2.0}
    results = [{**_result("A", 1.0, 1.0), "collision": wall}, {**_result("A", 9.0, 1.0), "collision": wall},
               {**_result("A", 1.0, 1.0), "collision": None}]
    assert collisions(results) == {"pairs": 2, "reached_paper": 1}
    assert collisions([_result("A", 1.0, 1.0)]) is None  # results from before the check: unknown, not zero


def test_outcome_against_truth_splits_done_and_failed_by_the_strict_criterion():
    results = [_result("A", 0.4, 3.0), _result("A", 1.0, 15.0), _result("A", 0.5, 16.0),  # done: there x2, not
               _result("A", 0.8, 2.0, outcome="failed"), _result("A", 3.0, 2.0, outcome="failed"),
               _result("A", None, None, outcome="error")]  # a crashed episode is neither DONE nor there
    assert outcome_truth(results) == {"done_there": 2, "done_not_there": 1, "failed_there": 1,
                                      "failed_not_there": 2, "done_precision": pytest.approx(200 / 3),
                                      "failed_there_share": pytest.approx(100 / 6)}
    assert outcome_truth([_result("A", 3.0, 2.0, outcome="failed")])["done_precision"] is None


def test_breakdown_bands_by_start_distance_and_visible_share():
    optimal = {"A": {"x": 0.0, "y": 0.0, "yaw_deg": 90.0}}

    def at(x: float, visible: float, pos: float) -> dict:
        return _result("A", pos, 1.0) | {"start_pose": {"x": x, "y": 0.0, "yaw_deg": 0.0},
                                         "start_visible_fraction": visible}

    results = [at(-3.0, 0.2, 0.5), at(5.0, 1.0, 9.0), at(9.99, 0.5, 0.5), at(12.0, 0.7, 0.5), at(40.0, 1.0, 0.5)]
    bands = by_start(results, optimal)
    distance = [(b["low"], b["high"], b["pair_count"], b["distance_accuracy_paper"]) for b in bands["distance_m"]]
    # a band holds low <= d < high: 5.0 m starts the second band; the unbounded ends are None
    assert distance == [(None, 5.0, 1, 100.0), (5.0, 10.0, 2, 50.0), (10.0, 15.0, 1, 100.0), (15.0, None, 1, 100.0)]
    visible = [(b["pair_count"], b["distance_accuracy_paper"]) for b in bands["visible_fraction"]]
    assert visible == [(1, 100.0), (2, 100.0), (2, 50.0)]


# --- variants ---------------------------------------------------------------------------------------------------

def test_default_variants_are_the_paper_against_ours():
    v = {x.key: x for x in select_variants("both", None, False)}
    assert list(v) == ["paper/monocular", "exact/monocular", "exact/stereo", "exact/geometric"]
    assert (v["paper/monocular"].normal_source, v["paper/monocular"].options.refine) == ("sim", False)
    assert (v["exact/monocular"].normal_source, v["exact/monocular"].options.refine) == ("sim", True)
    assert (v["exact/stereo"].normal_source, v["exact/stereo"].options.refine) == ("fit", True)
    assert v["exact/geometric"].options.refine and v["exact/geometric"].board_heights


def test_method_and_depth_narrow_the_set_and_ablations_use_the_first_variant():
    assert [x.key for x in select_variants("exact", None, False)] == ["exact/monocular", "exact/stereo",
                                                                      "exact/geometric"]
    unmeasured = select_variants("exact", "geometric", False, board_heights=False)
    assert [x.key for x in unmeasured] == ["exact/geometric/no-board-heights"] and not unmeasured[0].board_heights
    assert [x.key for x in select_variants("both", "stereo", False)] == ["paper/stereo", "exact/stereo"]
    assert [x.key for x in select_variants("paper", "sim", False)] == ["paper/sim"]
    abl = {x.key: x for x in select_variants("both", None, True)}
    off = {"paper/monocular/no-centralisation": "centralize", "paper/monocular/no-rotation": "rotate",
           "paper/monocular/no-translation": "translate"}
    for key, switch in off.items():
        o = abl[key].options
        assert getattr(o, switch) is False and o.refine is False
        assert sum(not getattr(o, s) for s in ("centralize", "rotate", "translate")) == 1
        assert (abl[key].method, abl[key].depth, abl[key].normal_source) == ("paper", "monocular", "sim")


def test_variant_config_swaps_depth_method_and_normals_only():
    cfg = load_robot_config(DEFAULT_ROBOT_CONFIG)
    new = select_variants("paper", "monocular", False)[0].robot_config(cfg)
    assert (new.depth.source, new.planner.method, new.perception.normal_source) == ("monocular", "paper", "sim")
    assert new.source == cfg.source and new.camera == cfg.camera and new.base == cfg.base


# --- the test set -----------------------------------------------------------------------------------------------

def test_boxes_overlap_needs_shared_area():
    assert boxes_overlap((0, 0, 10, 10), (9, 9, 20, 20))
    assert not boxes_overlap((0, 0, 10, 10), (10, 0, 20, 10))  # touching edges share no area
    assert not boxes_overlap((0, 0, 10, 10), (0, 11, 10, 20))


def test_sample_is_a_seeded_subset_of_the_full_set_and_evaluates_only_views_it_needs(tmp_path):
    world = load_world(DEFAULT_WORLD)
    cands = Candidates(world)
    n_pois = len(cands.pois)

    def fake_view(view: int) -> dict[str, float]:  # POI p qualifies in a view iff (view + p) % 5 == 0
        return {poi: 0.5 for p, poi in enumerate(cands.pois) if (view + p) % 5 == 0}

    def evaluator(cache, asked):
        def evaluate(views):
            assert not set(views) & set(cache.views), "asked again for a cached view"
            asked.extend(views)
            cache.views.update({v: fake_view(v) for v in views})
        return evaluate

    full_cache, asked_full = ViewCache(tmp_path / "full", "k"), []
    full = select_pairs(cands, full_cache, evaluator(full_cache, asked_full), None, 0)
    assert len(asked_full) == cands.views
    expected = [i for i in range(cands.count) if (i // n_pois + i % n_pois) % 5 == 0]
    assert [p.index for p in full] == expected
    full_index = {p.index: p for p in full}

    samples = []
    for seed in (0, 0, 1):
        cache, asked = ViewCache(tmp_path / f"s{seed}", "k"), []
        sample = select_pairs(cands, cache, evaluator(cache, asked), 40, seed)
        assert len(sample) == 40 and [p.index for p in sample] == sorted(p.index for p in sample)
        assert all(full_index[p.index] == p for p in sample)
        assert len(asked) < cands.views / 4  # a sample does not evaluate the whole grid
        samples.append([p.index for p in sample])
    assert samples[0] == samples[1] and samples[0] != samples[2]


# --- a small seeded run ----------------------------------------------------------------------------------------

SEED = 5


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    report = run_viewpoint_bench(world_path=DEFAULT_WORLD, config_path=DEFAULT_ROBOT_CONFIG, method="both",
                                 depth="sim", ablation=False, limit=3, workers=1, seed=SEED, out_dir=out,
                                 progress=False)
    return report, out


def _within(r, tol_m, tol_deg):
    return (r["position_error_m"] is not None and r["position_error_m"] <= tol_m
            and r["heading_error_deg"] <= tol_deg)


def test_small_run_report_matches_metrics_recomputed_from_its_pairs(small_run):
    report, _ = small_run
    assert report["pairs"] == 3
    assert set(report["variants"]) == {"paper/sim", "exact/sim"}
    for key, v in report["variants"].items():
        pairs = v["pairs"]
        assert len(pairs) == 3 and v["method"] == key.split("/")[0] and v["depth"] == "sim"
        for r in pairs:
            assert r["seed"] == SEED + r["pair"]
            ov, cam = report["optimal_viewpoints"][r["poi"]], r["final_camera_pose"]
            assert r["position_error_m"] == pytest.approx(math.hypot(cam["x"] - ov["x"], cam["y"] - ov["y"]))
            dyaw = (cam["yaw_deg"] - ov["yaw_deg"] + 180.0) % 360.0 - 180.0
            assert r["heading_error_deg"] == pytest.approx(abs(dyaw), abs=1e-6)
        per_poi = {}
        for poi in report["pois"]:
            mine = [r for r in pairs if r["poi"] == poi]
            if mine:
                per_poi[poi] = (100 * np.mean([_within(r, 5.0, 60.0) for r in mine]),
                                100 * np.mean([_within(r, 1.0, 15.0) for r in mine]),
                                100 * np.mean([(r["final_score"] or 0) >= 0.5 for r in mine]))
            else:
                assert v["per_poi"][poi]["distance_accuracy_paper"] is None
        for poi, (paper, strict, template) in per_poi.items():
            assert v["per_poi"][poi]["distance_accuracy_paper"] == pytest.approx(paper)
            assert v["per_poi"][poi]["distance_accuracy_strict"] == pytest.approx(strict)
            assert v["per_poi"][poi]["template_accuracy"] == pytest.approx(template)
        assert v["distance_accuracy_paper"] == pytest.approx(np.mean([a[0] for a in per_poi.values()]))
        assert v["distance_accuracy_strict"] == pytest.approx(np.mean([a[1] for a in per_poi.values()]))
        assert v["template_accuracy"] == pytest.approx(np.mean([a[2] for a in per_poi.values()]))
        assert v["distance_accuracy_paper_pooled"] == pytest.approx(
            100 * np.mean([_within(r, 5.0, 60.0) for r in pairs]))
        assert v["median_position_error_m"] == pytest.approx(statistics.median(r["position_error_m"]
                                                                               for r in pairs))
        steps = [ms for r in pairs for ms in r["perception_step_ms"]]
        assert steps and all(ms > 0 for ms in steps)
        assert v["speed"]["perception_step_ms_median"] == pytest.approx(statistics.median(steps))
        assert v["speed"]["loop_rate_hz_median"] == pytest.approx(
            statistics.median(e["loop_rate_hz"] for r in pairs for e in r["executions"]))
        done = [r for r in pairs if r["outcome"] == "done"]
        assert v["outcome_truth"]["done_there"] == sum(_within(r, 1.0, 15.0) for r in done)
        assert all(r["estimated_error_m"] is not None for r in done)
        hit = [r for r in pairs if r["collision"]]
        assert v["collisions"] == {"pairs": len(hit), "reached_paper": sum(_within(r, 5.0, 60.0) for r in hit)}
        bands = v["by_start"]["distance_m"]
        assert sum(b["pair_count"] for b in bands) == len(pairs)
        assert bands == by_start(pairs, report["optimal_viewpoints"])["distance_m"]
    assert report["speed"]["episodes"] == 6 and report["speed"]["episodes_per_s"] > 0


def test_small_run_pairs_are_in_the_test_set(small_run):
    """Every sampled POI is partly visible from the start camera (base pose + mount, computed here)."""
    from agent.kernel.interfaces import Intrinsics
    from mocks.renderer import Renderer

    report, _ = small_run
    cfg, world = load_robot_config(DEFAULT_ROBOT_CONFIG), load_world(DEFAULT_WORLD)
    cam = cfg.camera
    renderer = Renderer(world, Intrinsics.from_fov(cam.width, cam.height, math.radians(cam.hfov_deg)))
    m = cam.mount
    for r in report["variants"]["exact/sim"]["pairs"]:
        s = r["start_pose"]
        yaw = math.radians(s["yaw_deg"])
        x = s["x"] + math.cos(yaw) * m.x_m - math.sin(yaw) * m.y_m
        y = s["y"] + math.sin(yaw) * m.x_m + math.cos(yaw) * m.y_m
        view = renderer.render(x, y, m.z_m, yaw + m.yaw_rad, noise=False).sign(r["poi"])
        assert view is not None and view.visible_fraction > 0
        assert r["start_visible_fraction"] == pytest.approx(view.visible_fraction)


def test_small_run_pairs_match_episodes_run_directly(small_run):
    """The second variant reused the first one's readings of shared frames: its results are those of plain
    episodes with the same configuration and seed."""
    from agent.app.dry_run import SimSetup, run_episode
    from agent.state_machine import AgentOptions

    report, _ = small_run
    base = load_robot_config(DEFAULT_ROBOT_CONFIG)
    cfg = base.with_overrides(depth_source="sim", method="exact")
    sim = SimSetup.build(cfg, load_world(DEFAULT_WORLD))
    for r in report["variants"]["exact/sim"]["pairs"]:
        s = r["start_pose"]
        direct = run_episode(sim, poi=r["poi"], start=(s["x"], s["y"], math.radians(s["yaw_deg"])),
                             seed=SEED + r["pair"], options=AgentOptions(refine=True))
        assert direct.states == r["states"]
        assert direct.position_error_m == pytest.approx(r["position_error_m"], abs=1e-9)
        assert direct.final_score == r["final_score"]


def test_small_run_writes_report_files_and_caches_the_views(small_run):
    report, out = small_run
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk["pairs"] == 3 and set(on_disk["variants"]) == set(report["variants"])
    for key in ("distance_accuracy_paper", "distance_accuracy_strict", "template_accuracy",
                "median_position_error_m", "median_heading_error_deg", "per_poi"):
        assert all(key in v for v in on_disk["variants"].values())
    md = (out / "report.md").read_text()
    assert "Table 1" in md and "paper (reported)" in md and "| exact/sim |" in md and "81.8" in md
    img = cv2.imread(str(out / "plot.png"))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 300
    # a second selection of the same sample finds every view it needs in the cache file
    cache = ViewCache(out, report["test_set"]["cache"].rsplit("testset-", 1)[1].removesuffix(".json"))
    assert cache.loaded == report["test_set"]["views_cached"] > 0

    def must_not_evaluate(views):
        assert not views, f"views {views} were not cached"

    again = select_pairs(Candidates(load_world(DEFAULT_WORLD)), cache, must_not_evaluate, 3, SEED)
    assert [p.index for p in again] == [r["pair"] for r in report["variants"]["exact/sim"]["pairs"]]


@pytest.mark.slow
def test_results_do_not_depend_on_the_worker_count(tmp_path):
    def run(workers):
        return run_viewpoint_bench(world_path=DEFAULT_WORLD, config_path=DEFAULT_ROBOT_CONFIG, method="exact",
                                   depth="stereo", ablation=False, limit=4, workers=workers, seed=1,
                                   out_dir=tmp_path / str(workers), progress=False)

    one, two = run(1), run(2)
    keep = ("pair", "outcome", "states", "position_error_m", "heading_error_deg", "final_score")
    assert ([{k: r[k] for k in keep} for r in one["variants"]["exact/stereo"]["pairs"]]
            == [{k: r[k] for k in keep} for r in two["variants"]["exact/stereo"]["pairs"]])


def test_the_reported_command_can_be_pasted_from_the_repository(monkeypatch, tmp_path):
    from agent.app.eval.bench import _command

    args = dict(method="both", depth=None, ablation=True, limit=None, workers=2, seed=0, out_dir=Path("runs/b"),
                board_heights=True)
    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    assert _command(world_path=DEFAULT_WORLD, config_path=DEFAULT_ROBOT_CONFIG, **args) == (
        "gope bench viewpoint --world configs/worlds/kwanjeong_sim.yaml --config configs/robots/sim.yaml "
        "--method both --ablation --workers 2 --seed 0 --out runs/b")
    monkeypatch.chdir(tmp_path)  # elsewhere the paths stay absolute
    assert f"--world {DEFAULT_WORLD} " in _command(world_path=DEFAULT_WORLD, config_path=DEFAULT_ROBOT_CONFIG, **args)
