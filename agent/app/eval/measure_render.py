"""Render-time benchmark (not a test): `python -m agent.app.eval.measure_render [--frames N] [--stereo]`.

Renders 640 x 480 frames with depth, normals and sign views from the world's start nodes and headings, and prints
the median and 95th percentile wall time per frame. Pin it to one core for the project's number:
`OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 taskset -c 0 python -m agent.app.eval.measure_render`.
"""

from __future__ import annotations

import argparse
import math
import time

import cv2
import numpy as np

from agent.app.robot_config import DEFAULT_WORLD
from agent.kernel.interfaces import Intrinsics
from mocks.renderer import Renderer
from mocks.world import load_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", default=str(DEFAULT_WORLD))
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--hfov-deg", type=float, default=70.0)
    parser.add_argument("--stereo", action="store_true", help="time render_stereo (left render + right colour)")
    parser.add_argument("--threads", type=int, default=1, help="OpenCV threads (1 = the single-core requirement)")
    args = parser.parse_args()
    cv2.setNumThreads(args.threads)

    world = load_world(args.world)
    intrinsics = Intrinsics.from_fov(args.width, args.height, math.radians(args.hfov_deg))
    started = time.perf_counter()
    renderer = Renderer(world, intrinsics, seed=0)
    prepare_s = time.perf_counter() - started

    rng = np.random.default_rng(0)
    nodes = world.start_nodes()
    headings = world.start_headings_rad()
    poses = [(*nodes[i], headings[j]) for i, j in zip(rng.integers(0, len(nodes), args.frames),
                                                      rng.integers(0, len(headings), args.frames))]
    wall, cpu = [], []
    for frame, (x, y, yaw) in enumerate(poses):
        t0, c0 = time.perf_counter(), time.process_time()
        if args.stereo:
            renderer.render_stereo(x, y, 1.0, yaw, baseline_m=0.075, frame_index=frame)
        else:
            renderer.render(x, y, 1.0, yaw, frame_index=frame)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    what = "render_stereo" if args.stereo else "render"
    print(f"{what} {args.width}x{args.height}, {args.frames} frames from start nodes, cv2 threads {args.threads} "
          f"(scene preparation {prepare_s:.2f} s)")
    for name, times in (("wall", wall), ("cpu", cpu)):
        ms = np.array(times) * 1e3
        print(f"  {name}: median {np.median(ms):.1f} ms, p95 {np.percentile(ms, 95):.1f} ms, max {ms.max():.1f} ms")


if __name__ == "__main__":
    main()
