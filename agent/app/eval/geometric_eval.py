"""The geometric depth source (no model files) against renderer truth, side by side with the emulated networks,
stereo and the true depth, in two worlds.

Worlds: the shipped kwanjeong_sim with the robot config's camera (1.0 m up), and the shipped arcade_sim
(configs/worlds/arcade_sim.yaml: other facade angles, plain walls, signs on both sides, lettering without boards,
other faces and cases) with the camera ARCADE_CAMERA_HEIGHT_M = 0.6 m up; `--world` replaces both. `--views N`
grid views per world are drawn as perception_eval.sample_views draws them (seeded, each with its own camera noise
seed). Each view is captured by a MockCamera (true depth and normals) and a MockStereoCamera:
both see the same colour image. Every POI at least MIN_VISIBLE_FRACTION in view is looked for
(`Perception.observe`, depth source geometric); when the accepted box lies on its sign (perception_eval.owner_sign)
that same match is measured (`Perception.measure`) with each source:
- geometric: vanishing point, ground line (camera height = the mount's z_m), board height (the world's sign
  height, which the simulator's PoiSpec carries); geometric-ground: the same with no board height (the ground
  line alone, or refused);
- monocular: the emulated depth net and the emulated normal net (mocks.sim_perception), as the benchmark's
  monocular variant; stereo: semi-global matching, normals fitted to its depth; sim: the true depth, normals
  fitted (what measuring costs with perfect depth).
Errors over the measured: normal (degrees between the measured and the true facade lines) and scale (relative
z-depth error, vs the true z-depth of the sign centre); median and p90 of |error|, overall, by true z-depth band
and by facade angle band (the angle between the facade normal and the optical axis; < 5° is fronto-parallel). A
refused measurement counts in "measured", not in the errors.

    python -m agent.app.eval.geometric_eval --views 300 --seed 0 --out /tmp/geometric-eval
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from agent.app.eval.pool import evaluate
from agent.app.eval.perception_eval import MIN_VISIBLE_FRACTION, View, owner_sign, sample_views
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, WORLD_DIR, load_robot_config
from agent.kernel.config_error import ConfigError

SOURCES = ("geometric", "geometric-ground", "monocular", "stereo", "sim")
DEPTH_BANDS_M = (0.0, 4.0, 8.0, 12.0)          # [0, 4), [4, 8), [8, 12), [12, inf)
ANGLE_BANDS_DEG = (0.0, 5.0, 20.0, 40.0, 60.0)  # [0, 5) is fronto-parallel

# The second street, configs/worlds/arcade_sim.yaml, seen from a lower camera: that world differs from kwanjeong_sim
# in what the geometric source reads (facade angles, plain walls meeting the ground, a kerb-less asphalt half, boards
# 2.4 to 4.2 m up; its header comment lists the rest), and a camera 0.6 m up puts its horizon lower than the robot's.
ARCADE_WORLD = WORLD_DIR / "arcade_sim.yaml"
ARCADE_CAMERA_HEIGHT_M = 0.6


@dataclass(frozen=True)
class Case:
    """A world file and the camera height it is seen from (None: the robot config's)."""

    world: str
    camera_height_m: float | None = None

    def load(self):
        from mocks.world import load_world

        return load_world(self.world)


DEFAULT_CASES = (Case(str(DEFAULT_WORLD)), Case(str(ARCADE_WORLD), ARCADE_CAMERA_HEIGHT_M))


# --- one view -----------------------------------------------------------------------------------------------------

class ViewMeasurer:
    """Renders views of one case and measures every visible POI with every source (built once per process)."""

    def __init__(self, config_path: Path, case: Case) -> None:
        from agent.app.dry_run import SimSetup
        from mocks.stereo import StereoMatcher

        cfg = load_robot_config(config_path)
        if case.camera_height_m is not None:
            cfg = replace(cfg, camera=replace(cfg.camera, mount=replace(cfg.camera.mount, z_m=case.camera_height_m)))
        self.world = case.load()
        self.sim = SimSetup.build(cfg.with_overrides(depth_source="geometric"), self.world)
        self.stereo = StereoMatcher(self.sim.intrinsics, cfg.camera.stereo_baseline_m)
        self.geometric = self.sim.perception.depth

    def _sources(self, seed: int) -> dict[str, tuple[Any, Any]]:
        """Depth and normal source per name; the emulated nets seeded by the view."""
        from agent.app.assembly import make_depth_estimator, make_normal_estimator
        from agent.perception.depth import FrameDepth

        mono = self.sim.cfg.with_overrides(depth_source="monocular")
        mono = replace(mono, perception=replace(mono.perception, normal_source="sim", vanishing_normals=False))
        return {"geometric": (self.geometric, None), "geometric-ground": (self.geometric, None),
                "monocular": (make_depth_estimator(mono, simulated=True, seed=seed),
                              make_normal_estimator(mono, simulated=True, seed=seed)),
                "stereo": (FrameDepth("stereo"), None), "sim": (FrameDepth("sim"), None)}

    def frames(self, view: View):
        """The view's frame with true depth, its frame with stereo depth, and the ground-truth render."""
        from agent.kernel.clock import SimClock
        from mocks.mock_camera import MockCamera, MockStereoCamera

        cfg = self.sim.cfg
        pose = lambda: view.base_pose  # noqa: E731 - the camera asks for the base's true pose on every read
        with MockCamera(self.sim.renderer, pose, cfg.camera.mount, SimClock(), seed=view.noise_seed) as camera:
            truth_frame = camera.read()
            render = camera.last_render
        with MockStereoCamera(self.sim.renderer, pose, cfg.camera.mount, SimClock(),
                              baseline_m=cfg.camera.stereo_baseline_m, seed=view.noise_seed,
                              matcher=self.stereo) as camera:
            stereo_frame = camera.read()
        return truth_frame, stereo_frame, render

    def evaluate(self, view: View) -> list[dict[str, Any]]:
        from mocks.mock_camera import camera_world_pose

        _, _, _, cam_yaw = camera_world_pose(*view.base_pose, self.sim.cfg.camera.mount)
        truth_frame, stereo_frame, render = self.frames(view)
        perception = self.sim.perception
        records = []
        for name, poi in self.sim.pois.items():
            seen = render.sign(name)
            if seen is None or seen.visible_fraction < MIN_VISIBLE_FRACTION:
                continue
            perception.depth, perception.normals = self.geometric, None
            sighting = perception.observe(truth_frame, poi)
            base = {"node": view.node, "heading": view.heading, "poi": name,
                    "truth": self._truth(seen, name, cam_yaw)}
            if not sighting.found or owner_sign(_bounds(sighting.match.box.quad),
                                                [(s.name, s.box) for s in render.signs]) != name:
                records.append({**base, "source": None, "found": False, "reason": sighting.reason})
                continue
            for source, (depth, normals) in self._sources(view.noise_seed).items():
                perception.depth, perception.normals = depth, normals
                frame = stereo_frame if source == "stereo" else truth_frame
                spec = replace(poi, sign_height_m=None) if source == "geometric-ground" else poi
                records.append({**base, "source": source, "found": True,
                                **_measured(perception, frame, sighting.match, spec, base["truth"])})
        return records

    def _truth(self, seen, name: str, cam_yaw_rad: float) -> dict[str, Any]:
        sign = self.world.sign(name)
        normal_yaw = sign.normal_yaw_rad - cam_yaw_rad
        tilt = math.degrees(math.acos(float(np.clip(-math.cos(normal_yaw), -1.0, 1.0))))
        return {"z_depth_m": float(seen.center_z_depth_m), "normal": [math.cos(normal_yaw), math.sin(normal_yaw)],
                "facade_angle_deg": tilt, "visible_fraction": float(seen.visible_fraction)}


def _measured(perception, frame, match, poi, truth: dict[str, Any]) -> dict[str, Any]:
    """One source's measurement of a match and its errors, or why it was refused."""
    from agent.perception.measure import MeasureError

    try:
        m = perception.measure(frame, match, poi)
    except MeasureError as exc:
        return {"measured": False, "reason": str(exc)}
    o = m.observation
    angle = math.degrees(math.atan2(o.normal[1], o.normal[0]) - math.atan2(truth["normal"][1], truth["normal"][0]))
    return {"measured": True, "normal_deg": (angle + 90.0) % 180.0 - 90.0,  # a normal and its opposite: one facade
            "z_rel": (o.z_depth - truth["z_depth_m"]) / truth["z_depth_m"], "confidence": m.confidence,
            "details": {k: v for k, v in m.details.items() if isinstance(v, (int, float, str))}}


def _bounds(quad: np.ndarray) -> list[float]:
    q = np.asarray(quad, float)
    return [float(v) for v in (*q.min(axis=0), *q.max(axis=0))]


# --- metrics ------------------------------------------------------------------------------------------------------

def _spread(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "median": None, "p90": None}
    a = np.abs(np.asarray(values))
    return {"n": len(values), "median": float(np.median(a)), "p90": float(np.percentile(a, 90))}


def _banded(records: list[dict[str, Any]], key: str, edges: tuple[float, ...], error: str) -> list[dict[str, Any]]:
    out = []
    for lo, hi in zip(edges, (*edges[1:], None)):
        inside = [r[error] for r in records if r["truth"][key] >= lo and (hi is None or r["truth"][key] < hi)]
        out.append({"min": lo, "max": hi, **_spread(inside)})
    return out


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per source: the share measured, the errors overall and by band; for geometric, the scale cues used and why
    measurements were refused."""
    queries = [r for r in records if r["source"] is None or r["source"] == SOURCES[0]]
    out: dict[str, Any] = {"queries": len(queries), "found": sum(r["found"] for r in queries), "sources": {}}
    for source in SOURCES:
        mine = [r for r in records if r["source"] == source]
        ok = [r for r in mine if r["measured"]]
        out["sources"][source] = {
            "attempted": len(mine), "measured": len(ok),
            "normal_deg": _spread([r["normal_deg"] for r in ok]), "z_rel": _spread([r["z_rel"] for r in ok]),
            "by_depth": {e: _banded(ok, "z_depth_m", DEPTH_BANDS_M, e) for e in ("normal_deg", "z_rel")},
            "by_angle": {e: _banded(ok, "facade_angle_deg", ANGLE_BANDS_DEG, e) for e in ("normal_deg", "z_rel")},
            "scale_cues": dict(Counter(r["details"].get("scale_cue", "-") for r in ok).most_common()),
            "refused": dict(Counter(_reason_kind(r["reason"]) for r in mine if not r["measured"]).most_common())}
    return out


def _reason_kind(reason: str) -> str:
    """A refusal's reason, its first clause without numbers: "the scale cues disagree", "no scale", ..."""
    return re.sub(r"\d+(\.\d+)?", "#", reason.removeprefix("no geometry: ").split(":")[0])


# --- report -------------------------------------------------------------------------------------------------------

def _cell(e: dict[str, Any], percent: bool) -> str:
    if not e["n"]:
        return "–"
    k = 100.0 if percent else 1.0
    return f"{k * e['median']:.1f} / {k * e['p90']:.1f} ({e['n']})"


def _band_label(b: dict[str, Any], unit: str) -> str:
    return f"{b['min']:g}–{'' if b['max'] is None else format(b['max'], 'g')} {unit}"


def markdown(result: dict[str, Any]) -> str:
    s = result["settings"]
    lines = [f"Geometric depth vs the emulated nets, stereo and true depth: {s['views']} grid views per world "
             f"(seed {s['seed']}), every POI >= {MIN_VISIBLE_FRACTION:g} visible looked for, its accepted match "
             f"measured by every source. |error| median / p90 (n); normal in degrees, scale (z-depth) in %.", ""]
    for world in result["worlds"]:
        summary = world["summary"]
        lines += [f"## {world['name']} (camera {world['camera_height_m']:g} m up): {summary['found']} of "
                  f"{summary['queries']} visible POIs found on their sign", ""]
        for error, title, percent in (("normal_deg", "normal °", False), ("z_rel", "scale %", True)):
            for band_key, edges_title, unit in (("by_depth", "true z-depth", "m"), ("by_angle", "facade angle", "°")):
                bands = summary["sources"][SOURCES[0]][band_key][error]
                head = " | ".join(_band_label(b, unit) for b in bands)
                lines += [f"{title} by {edges_title}:", "",
                          f"| source | measured | all | {head} |", "|---" * (3 + len(bands)) + "|"]
                for source, st in summary["sources"].items():
                    cells = " | ".join(_cell(b, percent) for b in st[band_key][error])
                    lines.append(f"| {source} | {st['measured']}/{st['attempted']} | {_cell(st[error], percent)} | "
                                 f"{cells} |")
                lines.append("")
        for source in ("geometric", "geometric-ground"):
            st = summary["sources"][source]
            cues = ", ".join(f"{k} {v}" for k, v in st["scale_cues"].items()) or "none"
            refused = "; ".join(f"{k} ({v})" for k, v in st["refused"].items()) or "none"
            lines += [f"{source}: scale from {cues}; refused: {refused}.", ""]
    lines.append(f"Wall time {s['wall_time_s']:.0f} s, {s['workers']} worker(s).")
    return "\n".join(lines) + "\n"


# --- running ------------------------------------------------------------------------------------------------------

_worker: ViewMeasurer | None = None


def _init_worker(config_path: str, case: Case, single_thread: bool) -> None:
    global _worker
    if single_thread:  # two processes on two cores: one thread each
        import cv2

        from agent.perception import models

        cv2.setNumThreads(1)
        models.SESSION_THREADS = 1
    _worker = ViewMeasurer(Path(config_path), case)


def _run_view(task: tuple[int, View]) -> tuple[int, list[dict[str, Any]]]:
    index, view = task
    assert _worker is not None
    return index, _worker.evaluate(view)


def _results(tasks: list[tuple[int, View]], workers: int, config_path: Path, case: Case) -> Iterator[tuple]:
    return evaluate(_run_view, tasks, workers, _init_worker, (str(config_path), case, workers > 1))


def run(*, config_path: Path = DEFAULT_ROBOT_CONFIG, cases: tuple[Case, ...] = DEFAULT_CASES, views: int = 300,
        seed: int = 0, workers: int = 1, progress: bool = True) -> dict[str, Any]:
    """Evaluate every case; the summaries, settings and every record."""
    if workers < 1:
        raise ConfigError("--workers", "", workers, "expected at least 1")
    cfg = load_robot_config(config_path)
    if cfg.camera.driver != "sim":
        raise ConfigError(str(config_path), "camera.driver", cfg.camera.driver, "the evaluation needs a 'sim' camera")
    wall0 = time.perf_counter()
    worlds = []
    for case in cases:
        world = case.load()
        sample = sample_views(world.start_nodes(), world.start_headings_rad(), views, seed)
        done: dict[int, list[dict[str, Any]]] = {}
        for index, records in _results(list(enumerate(sample)), min(workers, views), config_path, case):
            done[index] = records
            if progress:
                sys.stderr.write(f"\rgeometric-eval {world.name}: {len(done)}/{views} views, "
                                 f"{time.perf_counter() - wall0:.0f} s ")
        if progress:
            sys.stderr.write("\n")
        records = [r for i in sorted(done) for r in done[i]]
        height = cfg.camera.mount.z_m if case.camera_height_m is None else case.camera_height_m
        worlds.append({"name": world.name, "camera_height_m": height, "summary": summarise(records),
                       "records": records})
    return {"worlds": worlds, "settings": {"views": views, "seed": seed, "workers": workers,
                                          "config": str(config_path), "cases": [c.world for c in cases],
                                          "wall_time_s": time.perf_counter() - wall0}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agent.app.eval.geometric_eval", description=__doc__.split("\n")[0])
    p.add_argument("--views", type=int, default=300, help="grid views per world (default 300)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="processes, each with its own simulator and sessions")
    p.add_argument("--world", type=Path, action="append",
                   help="a world file, seen from the config's camera (repeatable; default: kwanjeong_sim, and "
                        f"arcade_sim from {ARCADE_CAMERA_HEIGHT_M:g} m up)")
    p.add_argument("--config", type=Path, default=DEFAULT_ROBOT_CONFIG)
    p.add_argument("--json", action="store_true", help="print the summaries as JSON instead of Markdown")
    p.add_argument("--out", type=Path, help="folder for geometric-eval.json (with every record) and .md")
    a = p.parse_args(argv)
    cases = tuple(Case(str(w)) for w in a.world) if a.world else DEFAULT_CASES
    try:
        result = run(config_path=a.config, cases=cases, views=a.views, seed=a.seed, workers=a.workers)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    report = markdown(result)
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "geometric-eval.json").write_text(json.dumps(result, indent=1))
        (a.out / "geometric-eval.md").write_text(report)
    summaries = {w["name"]: w["summary"] for w in result["worlds"]}
    print(json.dumps(summaries, indent=2) if a.json else report, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
