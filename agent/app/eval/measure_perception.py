"""Benchmark (not a test): the whole perception step on 640 x 480 frames, beside RapidOCR's own call.

    python -m agent.app.eval.measure_perception [--frames 28] [--seed 0] [--multiscale refine|full]
                                           [--reference-python PATH] [--setup-reference]

Frames are the simulator's street (mocks.renderer) seen from seeded poses around each POI, or synthetic street
frames when the simulator is not available. Each frame is observed once (multi-scale detection, recognition of the
candidates, matching, measurement), after one warm-up observation per POI (its templates are prepared once).
The target is a median of at most 200 ms on the project's 2-core machine.

The reference is `RapidOCR()` (rapidocr-onnxruntime 1.4.4: the same PP-OCRv4 models with its own pre- and
post-processing, detection at its default 736 px short side, angle classifier, recognition) on the same frames,
one call per frame after a warm-up, run in a separate virtual environment (its dependencies would pull a
non-headless OpenCV into ours): `--setup-reference` creates it with pip. Machine load from other processes moves
both numbers; the ratio is the fairer figure.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from agent.config import PerceptionConfig

from agent.app.robot_config import DEFAULT_WORLD
from agent.perception.depth import FrameDepth
from agent.perception.pipeline import Perception, PoiSpec
from agent.kernel.interfaces import Frame, Intrinsics

TARGET_MS = 200.0
INTRINSICS = Intrinsics.from_fov(640, 480, math.radians(70))
REFERENCE_VENV = Path("/tmp/rapidvenv")
REFERENCE_PACKAGES = ["numpy", "onnxruntime", "opencv-python-headless", "pyclipper", "shapely", "pyyaml", "six",
                      "Pillow", "tqdm"]
REFERENCE_SCRIPT = """
import json, sys, time, cv2
from rapidocr_onnxruntime import RapidOCR
engine = RapidOCR()
paths = sys.argv[1:]
engine(cv2.imread(paths[0]))  # warm-up
times, texts = [], []
for p in paths:
    img = cv2.imread(p)
    t = time.perf_counter()
    result, _ = engine(img)
    times.append((time.perf_counter() - t) * 1000.0)
    texts.append([r[1] for r in (result or [])])
print(json.dumps({"times_ms": times, "texts": texts}))
"""


def rendered_frames(n: int, seed: int) -> list[tuple[Frame, PoiSpec]] | None:
    """Street frames from the simulator around its POIs, or None when the simulator is not available."""
    try:
        from mocks.renderer import Renderer
        from mocks.sign_templates import sign_templates
        from mocks.world import load_world, optimal_distance_m
    except ImportError:
        return None
    world = load_world(DEFAULT_WORLD)
    renderer = Renderer(world, INTRINSICS, seed=seed)
    pois = {s.name: PoiSpec(s.name, s.text, sign_templates(world, renderer, s.name), s.height_m)
            for s in world.pois()}
    rng = np.random.default_rng(seed)
    signs = world.pois()
    frames = []
    while len(frames) < n:
        sign = signs[len(frames) % len(signs)]
        heading = sign.normal_yaw_rad + math.radians(rng.uniform(-35, 35))
        distance = optimal_distance_m(sign.height_m, INTRINSICS.fy, INTRINSICS.height) * rng.uniform(0.7, 2.0)
        x, y = sign.x_m + distance * math.cos(heading), sign.y_m + distance * math.sin(heading)
        r = renderer.render(x, y, 1.0, heading + math.pi + math.radians(rng.uniform(-20, 20)),
                            frame_index=len(frames))
        frames.append((Frame(r.color, INTRINSICS, 0.0, r.depth_m, r.normals), pois[sign.name]))
    return frames


def synthetic_frames(n: int, seed: int) -> list[tuple[Frame, PoiSpec]]:
    from agent.app.eval.scenes import frontal_quad, oblique_quad, sign_panel, street_frame

    texts = ["PARIS BAGUETTE", "CAFE PASCUCCI", "LOTTERIA", "GS25", "CU", "HUGH GIMBAP", "LOTTE TOUR"]
    rng = np.random.default_rng(seed)
    frames = []
    for i in range(n):
        chosen = [texts[j] for j in rng.choice(len(texts), 4, replace=False)]
        quads = [frontal_quad(rng.uniform(120, 520), 70 + 110 * k, rng.uniform(24, 60), len(t) * 0.55 + 0.8)
                 if k % 2 else oblique_quad(rng.uniform(160, 480), 70 + 110 * k, 50, 34, 40 * len(t) ** 0.9)
                 for k, t in enumerate(chosen)]
        image, _ = street_frame(list(zip(chosen, quads)), seed=seed + i)
        depth = np.full(image.shape[:2], 8.0, np.float32)
        poi = PoiSpec(chosen[0], chosen[0], [sign_panel(chosen[0])[0]])
        frames.append((Frame(image, INTRINSICS, 0.0, depth), poi))
    return frames


def run_ours(frames: list[tuple[Frame, PoiSpec]], multiscale: str) -> dict:
    perception = Perception(PerceptionConfig(multiscale=multiscale), 0.5, depth=FrameDepth("sim"))
    for poi in {id(p): p for _, p in frames}.values():  # templates are prepared once per POI
        perception.observe(frames[0][0], poi)
    totals, stages, found = [], {}, 0
    for frame, poi in frames:
        t = time.perf_counter()
        sighting = perception.observe(frame, poi)
        totals.append((time.perf_counter() - t) * 1000.0)
        for k, v in sighting.timings_ms.items():
            stages.setdefault(k, []).append(v)
        found += sighting.found and sighting.observation is not None
    return {"totals": totals, "stages": {k: float(np.median(v)) for k, v in stages.items()}, "found": found}


def setup_reference(venv: Path) -> None:
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet"]
    subprocess.run(pip + REFERENCE_PACKAGES, check=True)
    subprocess.run(pip + ["--no-deps", "rapidocr-onnxruntime==1.4.4"], check=True)


def run_reference(python: Path, frames: list[tuple[Frame, PoiSpec]]) -> tuple[dict | None, str]:
    if not python.is_file():
        return None, (f"RapidOCR reference unavailable: no interpreter at {python} "
                      f"(run with --setup-reference to create {REFERENCE_VENV})")
    with tempfile.TemporaryDirectory(prefix="gope-bench-") as tmp:
        paths = []
        for i, (frame, _) in enumerate(frames):
            paths.append(str(Path(tmp) / f"{i:03d}.png"))
            cv2.imwrite(paths[-1], frame.color)
        done = subprocess.run([str(python), "-c", REFERENCE_SCRIPT, *paths], capture_output=True, text=True)
    if done.returncode != 0:
        return None, f"RapidOCR reference unavailable: it failed ({done.stderr.strip().splitlines()[-1:]})"
    return json.loads(done.stdout.strip().splitlines()[-1]), ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=28)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--multiscale", choices=["refine", "full"], default="refine",
                    help="perception.multiscale: larger scales on unresolved regions only, or on the whole frame")
    ap.add_argument("--reference-python", type=Path, default=REFERENCE_VENV / "bin" / "python")
    ap.add_argument("--setup-reference", action="store_true", help=f"create the reference venv {REFERENCE_VENV}")
    args = ap.parse_args(argv)
    if args.setup_reference:
        setup_reference(REFERENCE_VENV)

    frames = rendered_frames(args.frames, args.seed)
    source = "rendered street (mocks.renderer)"
    if frames is None:
        frames, source = synthetic_frames(args.frames, args.seed), "synthetic street frames (no simulator)"
    load = os.getloadavg()[0]
    ours = run_ours(frames, args.multiscale)
    median = float(np.median(ours["totals"]))
    print(f"frames: {len(frames)} x 640x480, {source}; load average before: {load:.2f} on {os.cpu_count()} cores")
    print(f"GOPE perception (scales {PerceptionConfig().detection_scales}, multiscale {args.multiscale}): median {median:.1f} ms, p90 {np.percentile(ours['totals'], 90):.1f} ms "
          f"(target <= {TARGET_MS:.0f} ms: {'met' if median <= TARGET_MS else 'NOT met'}); "
          f"POI found and measured in {ours['found']}/{len(frames)}")
    print("  median per stage: " + ", ".join(f"{k} {v:.1f} ms" for k, v in ours["stages"].items()))
    ref, why = run_reference(args.reference_python, frames)
    if ref is None:
        print(why)
        return 0
    ref_median = float(np.median(ref["times_ms"]))
    print(f"RapidOCR() reference: median {ref_median:.1f} ms, p90 {np.percentile(ref['times_ms'], 90):.1f} ms")
    print(f"ratio GOPE / RapidOCR: {median / ref_median:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
