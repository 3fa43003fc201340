"""agent.geometry against ground truth from random scenes (tests/agent/geometry_oracle.py), never against itself."""

from __future__ import annotations

import collections
import dataclasses
import math
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.geometry import (CameraMount, PathCommand, PoiObservation, apply_path, bearing_from_column, camera_goal,
                            plan_path, wrap_angle)
from agent.app.eval.geometry_eval import evaluate_methods
from tests.agent import geometry_oracle as oracle

TOL_M = 1e-6
TOL_RAD = 1e-6


def observe(scene: oracle.Scene, **changes: object) -> PoiObservation:
    obs = PoiObservation(bearing=scene.bearing, z_depth=scene.z_depth, normal=scene.normal,
                         height_ratio=scene.height_ratio, center_z_depth=scene.center_z_depth)
    return dataclasses.replace(obs, **changes) if changes else obs


def landing_error(scene: oracle.Scene, cmd: PathCommand) -> tuple[float, float]:
    camera = oracle.camera_after(scene, (cmd.center_turn, cmd.turn1, cmd.distance, cmd.turn2))
    return oracle.target_error(scene, camera)


def plan(scene: oracle.Scene, method: str = "exact", center: bool = True, **obs_changes: object) -> PathCommand:
    return plan_path(observe(scene, **obs_changes), scene.optimal_ratio, mount=CameraMount(*scene.mount),
                     method=method, center=center)


# --- exact method -------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def scenes() -> list[oracle.Scene]:
    return oracle.random_scenes(seed=20240601, count=3000)


def test_scenes_cover_all_six_cases_and_mounted_cameras(scenes):
    cases = collections.Counter(s.case for s in scenes)
    assert all(cases[c] >= 50 for c in range(1, 7)), cases
    mounted = sum(s.mount != (0.0, 0.0, 0.0) for s in scenes)
    assert 0.3 * len(scenes) < mounted < 0.7 * len(scenes)
    assert sum(s.params.normal_sign < 0 for s in scenes) > 0.3 * len(scenes)  # normals reported facing away


@pytest.mark.parametrize("center", [True, False])
def test_exact_lands_on_true_goal_in_every_case(scenes, center):
    worst: dict[tuple[int | None, bool], tuple[float, float]] = {}
    for scene in scenes:
        pos, head = landing_error(scene, plan(scene, center=center))
        key = (scene.case, scene.mount != (0.0, 0.0, 0.0))
        previous = worst.get(key, (0.0, 0.0))
        worst[key] = (max(previous[0], pos), max(previous[1], head))
    assert len(worst) == 12  # six cases, with and without a mount offset
    for key, (pos, head) in worst.items():
        assert pos < TOL_M and head < TOL_RAD, (key, pos, head)


def test_centre_false_has_no_centring_turn(scenes):
    assert all(plan(s, center=False).center_turn == 0.0 for s in scenes[:200])


def test_centring_turn_puts_poi_on_the_optical_axis(scenes):
    for scene in scenes[:1000]:
        turned = oracle.compose(oracle.compose(scene.base_pose, (0.0, 0.0, plan(scene).center_turn)), scene.mount)
        local = oracle.rotation(-turned[2]) @ (scene.sign_xy - np.array(turned[:2]))
        assert local[0] > 0 and abs(local[1]) < 1e-9, (scene.params, local)


def test_centring_turn_is_the_bearing_for_a_camera_on_the_rotation_centre(scenes):
    for scene in (s for s in scenes if s.mount == (0.0, 0.0, 0.0)):
        assert abs(plan(scene).center_turn - scene.bearing) < 1e-12


def test_centring_then_replanning_from_the_new_view_matches_the_single_plan():
    """geometry.md step 8: planning from the post-centring view gives the same path as the one command."""
    for scene in oracle.random_scenes(seed=7, count=300):
        first = plan(scene)
        turned_base = oracle.compose(scene.base_pose, (0.0, 0.0, first.center_turn))
        camera = oracle.compose(turned_base, scene.mount)
        depth = float((oracle.rotation(-camera[2]) @ (scene.sign_xy - np.array(camera[:2])))[0])
        rescene = oracle.build_scene(dataclasses.replace(
            scene.params, base_pose=turned_base, column_px=scene.cx, depth_m=depth,
            tilt_rad=scene.params.tilt_rad - first.center_turn))
        assert np.allclose(rescene.sign_xy, scene.sign_xy, atol=1e-9) and abs(rescene.bearing) < 1e-12
        second = plan(rescene, center=False)
        assert abs(wrap_angle(second.turn1 - first.turn1)) < 1e-9
        assert abs(second.distance - first.distance) < 1e-9
        assert abs(wrap_angle(second.turn2 - first.turn2)) < 1e-9


@pytest.mark.parametrize("tilt", [0.0, 1e-12, -1e-9, 1e-5, -1e-3])
@pytest.mark.parametrize("center", [True, False])
def test_exact_handles_fronto_parallel_facades(tilt, center):
    for scene in oracle.random_scenes(seed=11, count=200, tilt_rad=tilt):
        pos, head = landing_error(scene, plan(scene, center=center))
        assert pos < TOL_M and head < TOL_RAD


def test_reported_normal_sign_does_not_matter(scenes):
    for scene in scenes[:300]:
        flipped = tuple(-v for v in scene.normal)
        assert plan(scene) == plan(scene, normal=flipped)


def test_camera_goal_is_the_truth_in_the_camera_frame(scenes):
    for scene in scenes[:500]:
        (tx, ty), heading = camera_goal(observe(scene), scene.optimal_ratio)
        cam = scene.camera_pose
        truth = oracle.rotation(-cam[2]) @ (scene.goal_xy - np.array(cam[:2]))
        assert math.hypot(tx - truth[0], ty - truth[1]) < TOL_M
        assert oracle.angle_difference(heading, scene.goal_heading - cam[2]) < TOL_RAD


def test_a_near_unit_normal_is_normalised():
    obs = PoiObservation(bearing=0.1, z_depth=5.0, normal=np.array([-0.6, 0.8]) * 1.0005, height_ratio=0.05)
    assert obs.normal == pytest.approx((-0.6, 0.8), abs=1e-12)
    assert isinstance(obs.normal, tuple) and all(type(v) is float for v in obs.normal)


def test_ignoring_the_mount_misses_the_target():
    """Why the mount matters: geometry.md's (0.3, 0.1) m, 5° example leaves the camera well off target."""
    errors = []
    for scene in oracle.random_scenes(seed=3, count=300, mount=(0.3, 0.1, math.radians(5))):
        cmd = plan_path(observe(scene), scene.optimal_ratio, mount=CameraMount(), method="exact")
        errors.append(landing_error(scene, cmd)[0])
    assert 0.3 < float(np.median(errors)) < 3.0


# --- paper method ---------------------------------------------------------------------------------------------------

def nearly_centred(rng: np.random.Generator, p: oracle.SceneParams) -> oracle.SceneParams:
    """The POI a hundredth of a pixel or less off the centre column, the residual of a centring turn."""
    centre_column = (oracle.IMAGE_WIDTH - 1) / 2 + p.principal_offset_px
    offset = rng.uniform(1e-4, 1e-2) * rng.choice([-1.0, 1.0])
    tilt = math.radians(rng.uniform(5, 85)) * rng.choice([-1.0, 1.0])
    return dataclasses.replace(p, column_px=centre_column + offset, tilt_rad=tilt)


def test_paper_is_exact_where_its_equations_are():
    """Centred POI, λ_r = λ_or, facade tilted more than 5°, camera on the rotation centre."""
    cases = collections.Counter()
    for scene in oracle.random_scenes(seed=5, count=1000, mounted=False, tweak=nearly_centred):
        scene = oracle.build_scene(dataclasses.replace(scene.params, optimal_ratio=scene.height_ratio))
        cases[scene.case] += 1
        for center in (True, False):
            pos, head = landing_error(scene, plan(scene, "paper", center=center))
            assert pos < TOL_M and head < TOL_RAD, (scene.params, pos, head)
    assert all(cases[c] > 100 for c in (1, 2, 5, 6)), cases  # a centred POI has ∠CPR > 90° in cases 3-6


def test_paper_handles_a_poi_exactly_on_the_centre_column():
    for tilt in (math.radians(20), math.radians(-20)):
        obs = PoiObservation(bearing=0.0, z_depth=10.0, normal=(-math.cos(tilt), math.sin(tilt)), height_ratio=0.1,
                             center_z_depth=10.0)
        cmd = plan_path(obs, 0.1, method="paper")
        x, y, yaw = oracle.execute((0.0, 0.0, 0.0), (cmd.center_turn, cmd.turn1, cmd.distance, cmd.turn2))
        goal = np.array([10.0, 0.0]) + 10.0 * np.array([-math.cos(tilt), math.sin(tilt)])
        assert math.hypot(x - goal[0], y - goal[1]) < TOL_M
        assert oracle.angle_difference(yaw, -tilt) < TOL_RAD


def test_paper_lands_on_its_own_square_root_target_in_all_six_cases(scenes):
    """Off centre the paper's path (3)-(7) is still exact: it reaches P + PR·sqrt(λ_r/λ_or)·n facing the sign."""
    covered = set()
    for scene in (s for s in scenes if s.mount == (0.0, 0.0, 0.0)):
        covered.add(scene.case)
        pr = float(np.linalg.norm(scene.sign_xy - np.array(scene.camera_pose[:2])))
        target = scene.sign_xy + pr * math.sqrt(scene.height_ratio / scene.optimal_ratio) * scene.facing_normal
        for center in (True, False):
            cmd = plan(scene, "paper", center=center)
            x, y, yaw = oracle.camera_after(scene, (cmd.center_turn, cmd.turn1, cmd.distance, cmd.turn2))
            assert math.hypot(x - target[0], y - target[1]) < TOL_M, (scene.case, scene.params)
            assert oracle.angle_difference(yaw, scene.goal_heading) < TOL_RAD
        assert abs(plan(scene, "paper").center_turn - scene.bearing) < 1e-9  # (1) with the interior angle
    assert covered == set(range(1, 7))


def test_paper_square_root_stops_short():
    """From 15 m with a 5 m optimum the paper stops sqrt(15 · 5) ≈ 8.7 m from the sign; exact reaches 5 m."""
    rng = np.random.default_rng(1)
    params = oracle.random_params(rng, mounted=False, depth_m=15.0, tilt_rad=math.radians(20), column_offset_px=1e-3)
    scene = oracle.build_scene(params)
    fy = (oracle.IMAGE_WIDTH / 2) / math.tan(params.hfov_rad / 2)
    scene = oracle.build_scene(dataclasses.replace(
        params, optimal_ratio=fy * params.sign_height_m / (5.0 * oracle.IMAGE_HEIGHT)))
    for method, expected in (("paper", math.sqrt(15.0 * 5.0)), ("exact", 5.0)):
        cmd = plan(scene, method)
        x, y, _ = oracle.camera_after(scene, (cmd.center_turn, cmd.turn1, cmd.distance, cmd.turn2))
        assert math.hypot(x - scene.sign_xy[0], y - scene.sign_xy[1]) == pytest.approx(expected, abs=1e-6)


def test_paper_errs_off_the_exact_conditions(scenes):
    errors = [landing_error(s, plan(s, "paper"))[0] for s in scenes[:1000]]
    assert float(np.median(errors)) > 0.5


def test_paper_ignores_the_camera_mount(scenes):
    for scene in scenes[:200]:
        obs = observe(scene)
        mounted = plan_path(obs, scene.optimal_ratio, mount=CameraMount(0.3, -0.1, 0.4), method="paper")
        assert mounted == plan_path(obs, scene.optimal_ratio, method="paper")


# --- degenerate input -----------------------------------------------------------------------------------------------

GOOD = dict(bearing=0.2, z_depth=6.0, normal=(-0.8, 0.6), height_ratio=0.05, center_z_depth=5.0)


@pytest.mark.parametrize("field, value, words", [
    ("bearing", math.pi / 2, "bearing"), ("bearing", -2.0, "bearing"), ("bearing", math.nan, "bearing"),
    ("z_depth", 0.0, "z_depth"), ("z_depth", -1.0, "z_depth"), ("z_depth", math.inf, "z_depth"),
    ("height_ratio", 0.0, "height_ratio"), ("height_ratio", 1.5, "height_ratio"),
    ("height_ratio", math.nan, "height_ratio"),
    ("normal", (0.0, 0.0), "normal"), ("normal", (2.0, 0.0), "unit"), ("normal", (math.nan, 1.0), "normal"),
    ("normal", (1.0,), "normal"), ("normal", "ab", "normal"),
    ("center_z_depth", 0.0, "center_z_depth"), ("center_z_depth", math.inf, "center_z_depth"),
])
def test_bad_observation_is_refused(field, value, words):
    with pytest.raises(ValueError, match=words):
        PoiObservation(**{**GOOD, field: value})


@pytest.mark.parametrize("method", ["exact", "paper"])
@pytest.mark.parametrize("ratio", [0.0, -0.1, 1.0, 2.0, math.nan])
def test_bad_optimal_ratio_is_refused(method, ratio):
    with pytest.raises(ValueError, match="optimal_ratio"):
        plan_path(PoiObservation(**GOOD), ratio, method=method)


@pytest.mark.parametrize("method", ["exact", "paper"])
def test_edge_on_facade_is_refused(method):
    bearing = 0.3
    along_sight = (math.cos(bearing), math.sin(bearing))
    obs = PoiObservation(**{**GOOD, "bearing": bearing, "normal": (-along_sight[1], along_sight[0])})
    with pytest.raises(ValueError, match="edge-on"):
        plan_path(obs, 0.1, method=method)


def test_bad_mount_and_method_are_refused():
    with pytest.raises(ValueError, match="mount"):
        CameraMount(x=math.nan)
    with pytest.raises(ValueError, match="method"):
        plan_path(PoiObservation(**GOOD), 0.1, method="magic")
    with pytest.raises(ValueError, match="not beyond the camera"):  # camera looking back across the base
        plan_path(PoiObservation(**{**GOOD, "z_depth": 0.3, "bearing": 0.0}), 0.1, mount=CameraMount(0.5, 0, math.pi))


def test_paper_refusals():
    with pytest.raises(ValueError, match="center_z_depth"):
        plan_path(PoiObservation(**{**GOOD, "center_z_depth": None}), 0.1, method="paper")
    with pytest.raises(ValueError, match="fronto-parallel"):
        plan_path(PoiObservation(**{**GOOD, "normal": (-1.0, 0.0)}), 0.1, method="paper")
    # n · P < 0 but the normal leans more than 90° from the reversed optical axis
    with pytest.raises(ValueError, match="facing the camera plane"):
        plan_path(PoiObservation(**{**GOOD, "bearing": math.radians(60),
                                    "normal": (0.5, -math.sqrt(0.75))}), 0.1, method="paper")
    # the exact method has no trouble with either
    plan_path(PoiObservation(**{**GOOD, "normal": (-1.0, 0.0), "center_z_depth": None}), 0.1)


def test_path_command_validates():
    with pytest.raises(ValueError, match="distance"):
        PathCommand(0.0, 0.0, -1.0, 0.0, "exact")
    with pytest.raises(ValueError, match="turn2"):
        PathCommand(0.0, 0.0, 1.0, math.inf, "exact")


# --- text -----------------------------------------------------------------------------------------------------------

def test_describe_geometry_md_example():
    cmd = PathCommand(center_turn=0.0, turn1=-0.52, distance=7.0, turn2=1.40, method="exact")
    assert cmd.describe() == "1. POI is in center 2. Go straight 7.0m in the direction of right 30° 3. Turn left by 80°"


def test_describe_paper_example_and_dict():
    cmd = PathCommand(math.radians(-30), math.radians(-31), 6.4, math.radians(72.4), "paper")
    text = ("1. Turn right by 30° for POI centralization 2. Go straight 6.4m in the direction of right 31° "
            "3. Turn left by 72°")
    assert cmd.describe() == text
    d = cmd.as_dict()
    assert d == {"center_turn_deg": pytest.approx(-30), "turn1_deg": pytest.approx(-31), "distance_m": 6.4,
                 "turn2_deg": pytest.approx(72.4), "text": text}


def test_describe_tolerance_and_rounding():
    cmd = PathCommand(math.radians(1.9), math.radians(0.4), 0.04, math.radians(-2.5), "exact")
    assert cmd.describe() == "1. POI is in center 2. Go straight 0.0m in the direction of 0° 3. Turn right by 3°"
    assert cmd.describe(center_tolerance_rad=math.radians(1.0)).startswith("1. Turn left by 2° for POI")


# --- helpers ----------------------------------------------------------------------------------------------------------

def test_wrap_angle_edges():
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-0.5) == -0.5
    with pytest.raises(ValueError):
        wrap_angle(math.inf)


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_property(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    turns = (angle - wrapped) / (2 * math.pi)
    assert abs(turns - round(turns)) < 1e-9


def test_bearing_from_column():
    assert bearing_from_column(320.0, 500.0, 320.0) == 0.0
    assert bearing_from_column(420.0, 500.0, 320.0) == pytest.approx(-math.atan(0.2))
    assert bearing_from_column(220.0, 500.0, 320.0) == pytest.approx(math.atan(0.2))
    with pytest.raises(ValueError, match="fx"):
        bearing_from_column(1.0, 0.0, 320.0)


angles = st.floats(-math.pi, math.pi)


@given(st.tuples(st.floats(-50, 50), st.floats(-50, 50), angles), angles, angles, st.floats(0, 30), angles)
def test_apply_path_matches_stepwise_execution(pose, center, turn1, distance, turn2):
    x, y, yaw = apply_path(pose, PathCommand(center, turn1, distance, turn2, "exact"))
    ex, ey, eyaw = oracle.execute(pose, (center, turn1, distance, turn2))
    assert math.hypot(x - ex, y - ey) < 1e-9
    assert oracle.angle_difference(yaw, eyaw) < 1e-9 and -math.pi < yaw <= math.pi


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), tilt_deg=st.floats(-85, 85), depth=st.floats(0.5, 40),
       column=st.floats(0, oracle.IMAGE_WIDTH), mount=st.tuples(st.floats(-1, 1), st.floats(-1, 1), angles),
       center=st.booleans(), method_ratio=st.floats(0.01, 0.9))
def test_exact_lands_for_any_visible_scene(seed, tilt_deg, depth, column, mount, center, method_ratio):
    params = oracle.random_params(np.random.default_rng(seed), tilt_rad=math.radians(tilt_deg), depth_m=depth,
                                  column_px=column, mount=mount, optimal_ratio=method_ratio)
    scene = oracle.build_scene(params)
    if scene is None or scene.height_ratio > 1:
        return
    beyond_camera = np.linalg.norm(scene.sign_xy - np.array(scene.base_pose[:2])) > math.hypot(*mount[:2])
    if center and not beyond_camera:  # the optical axis cannot be swung onto a POI nearer than the camera
        with pytest.raises(ValueError, match="not beyond the camera"):
            plan(scene, center=center)
        return
    cmd = plan(scene, center=center)
    pos, head = landing_error(scene, cmd)
    assert pos < TOL_M and head < TOL_RAD


def test_describe_text_matches_the_command_property():
    pattern = re.compile(r"^1\. (POI is in center|Turn (left|right) by (\d+)° for POI centralization) "
                         r"2\. Go straight (\d+\.\d)m in the direction of ((left|right) (\d+)°|0°) "
                         r"3\. Turn ((left|right) by (\d+)°|by 0°)$")
    for scene in oracle.random_scenes(seed=9, count=300):
        cmd = plan(scene)
        m = pattern.match(cmd.describe())
        assert m, cmd.describe()
        assert float(m.group(4)) == pytest.approx(cmd.distance, abs=0.05 + 1e-9)
        if m.group(6):
            assert (m.group(6) == "left") == (cmd.turn1 > 0)
            assert int(m.group(7)) == pytest.approx(abs(math.degrees(cmd.turn1)), abs=0.5 + 1e-9)


def test_evaluate_methods_reports_the_gap():
    result = evaluate_methods(n_scenes=300, seed=1)
    assert result["scenes"] == 300 and result == evaluate_methods(n_scenes=300, seed=1)
    assert result["exact_worst_position_error_m"] < TOL_M and result["exact_worst_heading_error_rad"] < TOL_RAD
    assert result["paper_median_position_error_m"] > 0.5
    assert result["paper_p95_position_error_m"] >= result["paper_median_position_error_m"]
