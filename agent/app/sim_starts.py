"""Start poses in the simulated street, and which POIs are in view from them.

A POI is *in view* from a start pose when some of the sign is visible in the first camera frame and a detected text
box overlaps it: the benchmark's test set is the start/POI pairs that qualify so, and a dry-run naming a POI but no
start begins from a seeded pose of the world's start grid where that POI is in view (from anywhere else SEARCH may
well turn a full circle without it, which shows nothing of the method). Naming neither, it begins where the POI
nearest to the start, the one LOST picks, is in view. `sim` is a dry-run's `SimSetup` (the
street's renderer, the robot config and its perception).
"""

from __future__ import annotations

import math
import numpy as np

from agent.kernel.config_error import MISSING, ConfigError
from agent.kernel.poses import wrap_angle
from mocks.mock_camera import camera_world_pose
from mocks.world import World

START_FRAME_INDEX = 0  # the noise of the view the test set is decided on
FACING_LIMIT_RAD = math.radians(70.0)  # a sign seen more obliquely than this is rarely read at the start
MAX_START_RANGE_M = 15.0  # farther, trees and vans hide most signs from the grid
MIN_VISIBLE_FRACTION = 0.9  # a default start shows the whole sign, not a sliver at the image edge
MIN_SIGN_HEIGHT_PX = 20  # and tall enough that its text (about half the board) reads from the start
RENDERED_TRIES = 8  # candidate starts rendered before giving up


def default_start(world: World, seed: int) -> tuple[float, float, float]:
    """A seeded grid node and heading of the world's start grid."""
    rng = np.random.default_rng(seed)
    nodes, headings = world.start_nodes(), world.start_headings_rad()
    x, y = nodes[int(rng.integers(len(nodes)))]
    return x, y, headings[int(rng.integers(len(headings)))]


def boxes_overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    """Do two (x0, y0, x1, y1) boxes share some area?"""
    return min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1])


def view_pois(sim, start: tuple[float, float, float]) -> dict[str, float]:
    """POIs in view from this start pose, with their visible fractions."""
    render = sim.renderer.render(*camera_world_pose(*start, sim.cfg.camera.mount), noise=True,
                                 frame_index=START_FRAME_INDEX)
    boxes = sim.perception.detector.detect(render.color, sim.cfg.perception.detection_scales)
    rects = [(*b.quad.min(axis=0), *b.quad.max(axis=0)) for b in boxes]
    return {s.name: float(s.visible_fraction) for s in render.signs
            if s.is_poi and s.visible_fraction > 0 and any(boxes_overlap(r, s.box) for r in rects)}


def _nearest_poi(world: World, x: float, y: float) -> str:
    return min(world.pois(), key=lambda s: math.hypot(s.x_m - x, s.y_m - y)).name


def _facing_candidates(sim, poi: str, nearest_only: bool = False) -> list[tuple[float, float, float]]:
    """Start-grid poses whose camera has the sign inside its field of view, in range and facing it (geometry
    only: occluders and legibility are left to the render); with `nearest_only`, only nodes this POI is the
    nearest POI to."""
    sign = sim.world.sign(poi)
    half_fov = sim.intrinsics.horizontal_fov_rad / 2.0
    out = []
    for x, y in sim.world.start_nodes():
        if nearest_only and _nearest_poi(sim.world, x, y) != poi:
            continue
        for yaw in sim.world.start_headings_rad():
            cx, cy, _, cyaw = camera_world_pose(x, y, yaw, sim.cfg.camera.mount)
            dx, dy = sign.x_m - cx, sign.y_m - cy
            distance = math.hypot(dx, dy)
            if not 0.0 < distance <= MAX_START_RANGE_M:
                continue
            bearing = wrap_angle(math.atan2(dy, dx) - cyaw)
            facing = math.acos(max(-1.0, min(1.0, -(dx * sign.normal[0] + dy * sign.normal[1]) / distance)))
            if abs(bearing) < half_fov and facing < FACING_LIMIT_RAD:
                out.append((x, y, yaw))
    return out


def _whole_and_legible(sim, start: tuple[float, float, float], poi: str) -> bool:
    """The renderer's account (no detection: a render costs a fifth of a detection): the whole sign in the first
    frame and tall enough to read."""
    render = sim.renderer.render(*camera_world_pose(*start, sim.cfg.camera.mount), noise=False,
                                 frame_index=START_FRAME_INDEX)
    view = next((s for s in render.signs if s.name == poi), None)
    return (view is not None and view.visible_fraction >= MIN_VISIBLE_FRACTION
            and view.box[3] - view.box[1] >= MIN_SIGN_HEIGHT_PX)


def start_in_view(sim, poi: str, seed: int, nearest_only: bool = False) -> tuple[float, float, float]:
    """A seeded start-grid pose from which `poi` is in view, the whole sign visible (with `nearest_only`, from a
    node it is the nearest POI to)."""
    candidates = _facing_candidates(sim, poi, nearest_only)
    order = np.random.default_rng(seed).permutation(len(candidates))
    for i in order[:RENDERED_TRIES]:
        if _whole_and_legible(sim, candidates[i], poi):
            return candidates[i]
    raise ConfigError("--poi", "", poi, f"not in view from {min(len(candidates), RENDERED_TRIES)} seeded poses of "
                                        "the world's start grid that face it: give --start=X,Y,YAW_DEG")


def default_start_in_view(sim, seed: int) -> tuple[float, float, float]:
    """A dry-run's start when it names neither a start nor a POI: a seeded start-grid pose from which the POI
    nearest to it is in view (LOST picks the nearest POI to the pose belief, which errs by ~2 m)."""
    names = [s.name for s in sim.world.pois()]
    for i in np.random.default_rng(seed).permutation(len(names)):
        try:
            return start_in_view(sim, names[i], seed, nearest_only=True)
        except ConfigError:
            continue
    raise ConfigError("--start", "", MISSING, "no pose of the world's start grid sees the POI nearest to it: give "
                                              "--start=X,Y,YAW_DEG")
