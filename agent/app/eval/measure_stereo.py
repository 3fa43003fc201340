"""Stereo depth accuracy on rendered street views: median relative error per 2 m band from 2 to 10 m.

    python -m agent.app.eval.measure_stereo [--frames 72] [--seed 0]

Frames are rendered from seeded random capture nodes and headings of the simulated street with the simulated
robot's camera (640 x 480, 70 degree HFOV, 7.5 cm baseline, sensor noise on). The error is |stereo - true| / true
over pixels whose true z-depth lies in the band and that got a stereo depth; coverage is the share of those pixels
that got one. "signs" restricts to pixels inside signs that are at least half visible. Also printed: the share of
sky pixels left without depth (as they should be), and the time of the matcher alone, on one OpenCV thread.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from agent.app.assembly import camera_intrinsics
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, load_robot_config
from mocks.renderer import Renderer
from mocks.stereo import StereoMatcher
from mocks.world import load_world

BANDS_M = ((2.0, 4.0), (4.0, 6.0), (6.0, 8.0), (8.0, 10.0))


@dataclass(frozen=True)
class StereoFrame:
    left: np.ndarray
    right: np.ndarray
    true_depth_m: np.ndarray
    sign_mask: np.ndarray


@dataclass(frozen=True)
class BandStats:
    band_m: tuple[float, float]
    median_rel_error: float
    p90_rel_error: float
    coverage: float
    pixels: int


def rendered_frames(count: int, seed: int = 0) -> tuple[list[StereoFrame], StereoMatcher]:
    """`count` rendered pairs from random capture nodes and headings, and a matcher for the robot's camera."""
    cfg = load_robot_config(DEFAULT_ROBOT_CONFIG)
    world = load_world(DEFAULT_WORLD)
    intrinsics = camera_intrinsics(cfg)
    renderer = Renderer(world, intrinsics, seed=seed)
    nodes, headings = world.start_nodes(), world.start_headings_rad()
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(count):
        x, y = nodes[int(rng.integers(len(nodes)))]
        yaw = headings[int(rng.integers(len(headings)))]
        left, right = renderer.render_stereo(x, y, cfg.camera.mount.z_m, yaw,
                                             baseline_m=cfg.camera.stereo_baseline_m, frame_index=i)
        mask = np.zeros(left.depth_m.shape, bool)
        for view in left.signs:
            if view.visible_fraction >= 0.5:
                x0, y0, x1, y1 = view.box
                mask[y0:y1, x0:x1] = True
        frames.append(StereoFrame(left.color, right, left.depth_m, mask))
    return frames, StereoMatcher(intrinsics, cfg.camera.stereo_baseline_m)


def band_stats(depths: list[np.ndarray], frames: list[StereoFrame], signs_only: bool = False) -> list[BandStats]:
    """Error statistics of estimated depth maps against the frames' true depth, per band."""
    stats = []
    for lo, hi in BANDS_M:
        errors, in_band = [], 0
        for depth, frame in zip(depths, frames):
            truth = frame.true_depth_m
            sel = (truth >= lo) & (truth < hi)
            if signs_only:
                sel &= frame.sign_mask
            in_band += int(np.count_nonzero(sel))
            got = sel & np.isfinite(depth)
            errors.append(np.abs(depth[got] - truth[got]) / truth[got])
        e = np.concatenate(errors)
        stats.append(BandStats((lo, hi), float(np.median(e)) if e.size else math.nan,
                               float(np.percentile(e, 90)) if e.size else math.nan,
                               e.size / in_band if in_band else math.nan, int(e.size)))
    return stats


def sky_hole_share(depths: list[np.ndarray], frames: list[StereoFrame]) -> float:
    """Share of sky pixels (no true return) that the estimate leaves without depth."""
    sky = np.concatenate([depth[np.isinf(frame.true_depth_m)] for depth, frame in zip(depths, frames)])
    return float(np.mean(np.isinf(sky))) if sky.size else math.nan


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=72)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    cv2.setNumThreads(1)
    frames, matcher = rendered_frames(args.frames, args.seed)
    variants = {"refined": matcher,
                "sgbm only": StereoMatcher(matcher.intrinsics, matcher.baseline_m, refine_iterations=0)}
    print(f"{len(frames)} rendered frames, seed {args.seed}; median relative error (p90, coverage) per band")
    for name, m in variants.items():
        times, depths = [], []
        for f in frames:
            t0 = time.perf_counter()
            depths.append(m.depth(f.left, f.right))
            times.append(time.perf_counter() - t0)
        for scope, signs_only in (("all", False), ("signs", True)):
            cells = [f"{s.band_m[0]:.0f}-{s.band_m[1]:.0f} m: {100 * s.median_rel_error:.2f}% "
                     f"({100 * s.p90_rel_error:.1f}%, {s.coverage:.2f})" for s in band_stats(depths, frames, signs_only)]
            print(f"  {name:9s} {scope:5s} " + "  ".join(cells))
        print(f"  {name:9s} sky left as holes {100 * sky_hole_share(depths, frames):.0f}%; "
              f"{1000 * np.median(times):.0f} ms per frame (median, one thread)")


if __name__ == "__main__":
    main()
