"""Perception on rendered street frames, scored against the renderer's ground truth, per POI and depth source.

Sample: `--views N` distinct (grid node, heading) views of the world's start grid, drawn without replacement by
`numpy.random.default_rng(seed)`, each with its own camera noise seed from the same generator. The camera's pose is
the base pose (node, heading) composed with the robot config's mount. Every view is captured once per depth source
with a fresh mock camera seeded by the view's noise seed (`MockCamera` for `sim`: the simulator's true z-depth;
`MockStereoCamera` for `stereo`: semi-global matching on a rendered pair); both see the same colour image. Every POI
of the world is queried on every frame: `Perception.observe(frame, poi)`, normals fitted from the depth.

Ground truth per (view, POI), from the render's sign views: the visible share of the sign, its visible box, its
centre's column and z-depth, its image height (mean length of its quad's vertical edges) and its facade normal in
the top-view camera frame (the sign's outward normal yaw minus the camera yaw).

What a query's answer is: `found` is an accept. The accepted box belongs to the sign whose visible box it overlaps
most (by area, among every sign in the render, POI or not); a box overlapping no sign belongs to none.
- correct accept: accepted, and the box belongs to the queried POI's sign;
- wrong accept: accepted, and the box belongs to another sign (a distractor or another POI) or to none;
- recall (legible): over queries whose POI sign is at least MIN_VISIBLE_FRACTION visible and whose visible box is at
  least MIN_LEGIBLE_HEIGHT_PX tall, the share of correct accepts; recall (visible): the same without the height test;
- wrong-accept rate: wrong accepts over all queries of that POI (pooled: over all queries);
- measurement errors, over correct accepts that were measured: bearing (deg, measured minus the bearing of the true
  centre's column, atan2(-(u - cx) / fx, 1)), z-depth (relative, vs the true z-depth of the sign centre), normal
  (deg, the angle between the measured and the true facade lines, so in [0, 90]), height ratio (relative, vs the
  true image height / image height). Median and p90 of the absolute errors; the median signed error as bias;
- why a legible POI was missed: not detected (no box on its sign), detected but not read (no text), read but scored
  below the acceptance score (with the median of those scores), or another sign accepted;
- recall of visible signs by their visible box height, and of legible signs by viewing angle (between the facade
  normal and the way back to the camera: text seen obliquely is compressed and slanted);
- latency: wall time of each observe() call (ms), median and p95. With more than one worker each process runs its
  models on one thread, so the figure is a single-thread one.

    python -m agent.app.eval.perception_eval --views 300 --seed 0 --depth sim,stereo --workers 2 --out /tmp/perception-eval
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from agent.kernel.config_error import ConfigError

from agent.config import RobotConfig

from agent.app.eval.pool import evaluate
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, load_robot_config

DEPTH_SOURCES = ("sim", "stereo")
MIN_VISIBLE_FRACTION = 0.5
MIN_LEGIBLE_HEIGHT_PX = 12
HEIGHT_BINS_PX = (0, 12, 20, 40, 80)  # recall of visible signs by visible box height: [0, 12), ... [80, inf)
VIEW_ANGLE_BINS_DEG = (0, 30, 45, 60, 75)  # recall of legible signs by the angle between line of sight and normal
MAX_SEED = 2 ** 32  # the mock camera's seed range
ERRORS = ("bearing_deg", "z_rel", "normal_deg", "ratio_rel")


@dataclass(frozen=True)
class View:
    """One sampled view: grid node x heading, the base pose there (world frame) and the camera noise seed."""

    node: int
    heading: int
    base_pose: tuple[float, float, float]
    noise_seed: int


def sample_views(nodes: list[tuple[float, float]], headings_rad: list[float], count: int, seed: int) -> list[View]:
    """`count` distinct node x heading views, seeded; in node-then-heading order."""
    total = len(nodes) * len(headings_rad)
    if not 1 <= count <= total:
        raise ConfigError("--views", "", count, f"expected 1 to {total} (the world's nodes x headings)")
    rng = np.random.default_rng(seed)
    picks = np.sort(rng.choice(total, count, replace=False))
    noise = rng.integers(0, MAX_SEED, count)
    views = []
    for pick, noise_seed in zip(picks, noise):
        node, heading = divmod(int(pick), len(headings_rad))
        x, y = nodes[node]
        views.append(View(node, heading, (float(x), float(y), float(headings_rad[heading])), int(noise_seed)))
    return views


# --- one view -----------------------------------------------------------------------------------------------------

class ViewEvaluator:
    """Renders views and runs perception on them; built once per process (its SimSetup holds the sessions)."""

    def __init__(self, cfg: RobotConfig, world) -> None:
        from agent.app.dry_run import SimSetup
        from mocks.stereo import StereoMatcher

        self.sim = SimSetup.build(cfg, world)
        self.stereo = StereoMatcher(self.sim.intrinsics, cfg.camera.stereo_baseline_m)
        self.depth = {d: self._depth_estimator(d) for d in DEPTH_SOURCES}
        self.sim.perception.normals = None  # the facade normal is fitted to the depth around the sign

    def _depth_estimator(self, source: str):
        from agent.app.assembly import make_depth_estimator

        return make_depth_estimator(self.sim.cfg.with_overrides(depth_source=source), simulated=True)

    def frame(self, view: View, depth: str):
        """The view's frame from a fresh camera of that depth source, and the ground-truth render."""
        from agent.kernel.clock import SimClock
        from mocks.mock_camera import MockCamera, MockStereoCamera

        sim, cfg = self.sim, self.sim.cfg

        def pose() -> tuple[float, float, float]:  # the camera asks for the base's true pose on every read
            return view.base_pose

        if depth == "stereo":
            camera = MockStereoCamera(sim.renderer, pose, cfg.camera.mount, SimClock(),
                                      baseline_m=cfg.camera.stereo_baseline_m, seed=view.noise_seed,
                                      matcher=self.stereo)
        else:
            camera = MockCamera(sim.renderer, pose, cfg.camera.mount, SimClock(), seed=view.noise_seed)
        with camera:
            frame = camera.read()
        return frame, camera.last_render

    def evaluate(self, view: View, depths: Iterable[str]) -> list[dict[str, Any]]:
        """One record per depth source x POI."""
        from mocks.mock_camera import camera_world_pose

        cam_x, cam_y, _, cam_yaw = camera_world_pose(*view.base_pose, self.sim.cfg.camera.mount)
        records = []
        for depth in depths:
            frame, render = self.frame(view, depth)
            self.sim.perception.depth = self.depth[depth]
            for name, spec in self.sim.pois.items():
                t0 = time.perf_counter()
                sighting = self.sim.perception.observe(frame, spec)
                latency_ms = (time.perf_counter() - t0) * 1000.0
                records.append({
                    "node": view.node, "heading": view.heading, "noise_seed": view.noise_seed,
                    "base_pose": list(view.base_pose), "camera_pose": [cam_x, cam_y, cam_yaw],
                    "depth": depth, "poi": name,
                    "truth": self._truth(render, name, cam_yaw),
                    **_answer(sighting, render.signs, name), "latency_ms": latency_ms})
        return records

    def _truth(self, render, poi: str, cam_yaw_rad: float) -> dict[str, Any]:
        view = render.sign(poi)
        if view is None:
            return {"visible_fraction": 0.0}
        k = self.sim.intrinsics
        q = np.asarray(view.quad, float)
        height_px = (np.linalg.norm(q[3] - q[0]) + np.linalg.norm(q[2] - q[1])) / 2.0
        sign = self.sim.world.sign(poi)
        normal_yaw = sign.normal_yaw_rad - cam_yaw_rad
        to_camera = np.array(render.camera_pose[:2]) - [sign.x_m, sign.y_m]
        view_angle = math.acos(float(np.clip(sign.normal @ to_camera / np.linalg.norm(to_camera), -1.0, 1.0)))
        return {"visible_fraction": float(view.visible_fraction), "box": list(view.box),
                "box_height_px": view.box[3] - view.box[1], "center_px": list(view.center_px),
                "bearing_rad": math.atan2(-(view.center_px[0] - k.cx) / k.fx, 1.0),
                "z_depth_m": float(view.center_z_depth_m), "normal": [math.cos(normal_yaw), math.sin(normal_yaw)],
                "height_ratio": float(height_px / k.height), "view_angle_deg": math.degrees(view_angle)}


def _answer(sighting, signs, poi: str) -> dict[str, Any]:
    """What perception answered, which true sign its accepted box belongs to, and the best-scored box on the
    POI's own sign (None when no box was detected on it)."""
    sign_boxes = [(s.name, s.box) for s in signs]
    out: dict[str, Any] = {"found": bool(sighting.found), "reason": sighting.reason, "score": None,
                           "matched_text": None, "matched_box": None, "matched_sign": None, "observation": None,
                           "poi_sign_best": None}
    if sighting.match is not None:
        box = _bounds(sighting.match.box.quad)
        out.update(score=float(sighting.match.score), matched_text=sighting.match.text, matched_box=box,
                   matched_sign=owner_sign(box, sign_boxes))
    on_sign = [c for c in sighting.candidates if owner_sign(_bounds(c.box.quad), sign_boxes) == poi]
    if on_sign:
        best = max(on_sign, key=lambda c: c.score)
        out["poi_sign_best"] = {"text": best.text, "score": float(best.score), "breakdown": dict(best.breakdown)}
    o = sighting.observation
    if o is not None:
        out["observation"] = {"bearing_rad": o.bearing, "z_depth_m": o.z_depth, "normal": list(o.normal),
                              "height_ratio": o.height_ratio, "confidence": float(sighting.confidence),
                              "measure": {k: v for k, v in sighting.details.items()
                                          if isinstance(v, (int, float, str))}}
    return out


def _bounds(quad: np.ndarray) -> list[float]:
    q = np.asarray(quad, float)
    return [float(v) for v in (*q.min(axis=0), *q.max(axis=0))]


def owner_sign(box: list[float], signs: list[tuple[str, Iterable[float]]]) -> str | None:
    """The sign whose (x0, y0, x1, y1) visible box overlaps `box` by the largest area, or None if none does."""
    best, best_area = None, 0.0
    for name, (x0, y0, x1, y1) in signs:
        area = max(0.0, min(box[2], x1) - max(box[0], x0)) * max(0.0, min(box[3], y1) - max(box[1], y0))
        if area > best_area:
            best, best_area = name, area
    return best


# --- metrics ------------------------------------------------------------------------------------------------------

def is_visible(record: dict[str, Any]) -> bool:
    return record["truth"]["visible_fraction"] >= MIN_VISIBLE_FRACTION


def is_legible(record: dict[str, Any]) -> bool:
    return is_visible(record) and record["truth"]["box_height_px"] >= MIN_LEGIBLE_HEIGHT_PX


def is_correct_accept(record: dict[str, Any]) -> bool:
    return record["found"] and record["matched_sign"] == record["poi"]


def is_wrong_accept(record: dict[str, Any]) -> bool:
    return record["found"] and record["matched_sign"] != record["poi"]


def miss_cause(record: dict[str, Any]) -> str:
    """Why a query whose POI sign was in view got no correct accept."""
    if record["found"]:
        return "another sign accepted"
    best = record["poi_sign_best"]
    if best is None:
        return "not detected"
    return "read, scored below" if best["text"] else "detected, not read"


def measurement_errors(record: dict[str, Any]) -> dict[str, float] | None:
    """Signed errors of a correct accept's measurement (see the module docstring), None if not measured."""
    o, t = record["observation"], record["truth"]
    if o is None or not is_correct_accept(record):
        return None
    angle = math.degrees(math.atan2(o["normal"][1], o["normal"][0]) - math.atan2(t["normal"][1], t["normal"][0]))
    line_angle = (angle + 90.0) % 180.0 - 90.0  # a normal and its opposite are the same facade
    return {"bearing_deg": math.degrees(o["bearing_rad"] - t["bearing_rad"]),
            "z_rel": (o["z_depth_m"] - t["z_depth_m"]) / t["z_depth_m"],
            "normal_deg": line_angle,
            "ratio_rel": (o["height_ratio"] - t["height_ratio"]) / t["height_ratio"]}


def _rate(hits: int, total: int) -> dict[str, Any]:
    return {"rate": hits / total if total else None, "hits": hits, "of": total}


def _spread(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "median": None, "p90": None, "bias": None}
    a = np.asarray(values)
    return {"n": len(values), "median": float(np.median(np.abs(a))), "p90": float(np.percentile(np.abs(a), 90)),
            "bias": float(np.median(a))}


def poi_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Recall, wrong accepts and measurement errors over these records (one POI's, or pooled)."""
    legible = [r for r in records if is_legible(r)]
    visible = [r for r in records if is_visible(r)]
    wrong = [r for r in records if is_wrong_accept(r)]
    errors = [e for e in (measurement_errors(r) for r in records) if e is not None]
    correct = [r for r in records if is_correct_accept(r)]
    misses = [r for r in legible if not is_correct_accept(r)]
    below = [r["poi_sign_best"]["score"] for r in misses if miss_cause(r) == "read, scored below"]
    return {
        "queries": len(records),
        "recall_legible": _rate(sum(map(is_correct_accept, legible)), len(legible)),
        "recall_visible": _rate(sum(map(is_correct_accept, visible)), len(visible)),
        "wrong_accept": _rate(len(wrong), len(records)),
        "wrong_accepted_as": dict(Counter(r["matched_sign"] or "(no sign)" for r in wrong).most_common()),
        "wrong_accept_while_poi_visible": sum(r["truth"]["visible_fraction"] > 0 for r in wrong),
        "correct_accepts": len(correct),
        "correct_not_legible": sum(not is_legible(r) for r in correct),
        "unmeasured": sum(r["observation"] is None for r in correct),
        "legible_misses": dict(Counter(map(miss_cause, misses)).most_common()),
        "below_threshold_median_score": float(np.median(below)) if below else None,
        "errors": {key: _spread([e[key] for e in errors]) for key in ERRORS},
    }


def recall_bins(records: list[dict[str, Any]], key: str, edges: tuple[float, ...]) -> list[dict[str, Any]]:
    """Recall over these records binned by a ground-truth value: [edges[0], edges[1]), ... [edges[-1], inf)."""
    bins = []
    for lo, hi in zip(edges, (*edges[1:], None)):
        inside = [r for r in records if r["truth"][key] >= lo and (hi is None or r["truth"][key] < hi)]
        bins.append({"min": lo, "max": hi, **_rate(sum(map(is_correct_accept, inside)), len(inside))})
    return bins


def _latency(records: list[dict[str, Any]]) -> dict[str, Any]:
    ms = [r["latency_ms"] for r in records]
    if not ms:
        return {"n": 0, "median": None, "p95": None}
    return {"n": len(ms), "median": float(np.median(ms)), "p95": float(np.percentile(ms, 95))}


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per depth source: per-POI and pooled stats, recall by height and by viewing angle, latency; and the latency
    over all calls."""
    out: dict[str, Any] = {"depths": {}, "latency_ms": _latency(records)}
    for depth in dict.fromkeys(r["depth"] for r in records):
        mine = [r for r in records if r["depth"] == depth]
        pois = list(dict.fromkeys(r["poi"] for r in mine))
        out["depths"][depth] = {
            "pois": {p: poi_stats([r for r in mine if r["poi"] == p]) for p in pois},
            "pooled": poi_stats(mine),
            "recall_by_height_px": recall_bins([r for r in mine if is_visible(r)], "box_height_px", HEIGHT_BINS_PX),
            "recall_by_view_angle_deg": recall_bins([r for r in mine if is_legible(r)], "view_angle_deg",
                                                    VIEW_ANGLE_BINS_DEG),
            "latency_ms": _latency(mine)}
    return out


# --- report -------------------------------------------------------------------------------------------------------

def _fmt_rate(r: dict[str, Any], percent: bool = False) -> str:
    if r["rate"] is None:
        return "–"
    return f"{100 * r['rate']:.2f}% ({r['hits']}/{r['of']})" if percent else f"{r['rate']:.2f} ({r['hits']}/{r['of']})"


def _fmt_bins(bins: list[dict[str, Any]], unit: str) -> str:
    return ", ".join(f"{b['min']:g}-{'' if b['max'] is None else format(b['max'], 'g')} {unit} {_fmt_rate(b)}"
                     for b in bins)


def _fmt_error(e: dict[str, Any], percent: bool) -> str:
    if e["median"] is None:
        return "–"
    k = 100.0 if percent else 1.0
    return f"{k * e['median']:.1f} / {k * e['p90']:.1f}"


def markdown(summary: dict[str, Any]) -> str:
    """Per depth source: a table of per-POI rows and a pooled row, wrong accepts by what was accepted, recall by
    sign height, and latency."""
    s = summary["settings"]
    lines = [f"Perception on {s['views']} rendered views (seed {s['seed']}) of {s['world']}, every POI queried on "
             f"every frame. Recall (legible): POI sign >= {MIN_VISIBLE_FRACTION:g} visible and visible box >= "
             f"{MIN_LEGIBLE_HEIGHT_PX} px tall; recall (visible): >= {MIN_VISIBLE_FRACTION:g} visible. Wrong accepts "
             f"over all queries. Errors over correct, measured accepts: |error| median / p90.", ""]
    for depth, d in summary["depths"].items():
        lines += [f"### depth `{depth}` (normals fitted from depth)", "",
                  "| POI | recall (legible) | recall (visible) | wrong accepts | bearing ° | z-depth % | normal ° "
                  "| height ratio % | measured |", "|---|---|---|---|---|---|---|---|---|"]
        for name, st in [*d["pois"].items(), ("**pooled**", d["pooled"])]:
            e = st["errors"]
            lines.append(f"| {name} | {_fmt_rate(st['recall_legible'])} | {_fmt_rate(st['recall_visible'])} | "
                         f"{_fmt_rate(st['wrong_accept'], percent=True)} | {_fmt_error(e['bearing_deg'], False)} | "
                         f"{_fmt_error(e['z_rel'], True)} | {_fmt_error(e['normal_deg'], False)} | "
                         f"{_fmt_error(e['ratio_rel'], True)} | {e['bearing_deg']['n']} |")
        wrong = [f"{poi} as {what} x{n}" for poi, st in d["pois"].items()
                 for what, n in st["wrong_accepted_as"].items()]
        pooled = d["pooled"]
        misses = "; ".join(f"{why}: {n}" + (f" (median score {pooled['below_threshold_median_score']:.2f})"
                                            if why == "read, scored below" else "")
                           for why, n in pooled["legible_misses"].items())
        lat = d["latency_ms"]
        lines += ["", f"Wrong accepts: {'; '.join(wrong) or 'none'}.",
                  f"Legible misses: {misses or 'none'}.",
                  f"Recall of visible signs by visible box height: {_fmt_bins(d['recall_by_height_px'], 'px')}.",
                  f"Recall of legible signs by viewing angle: {_fmt_bins(d['recall_by_view_angle_deg'], '°')}.",
                  f"observe() latency: median {lat['median']:.0f} ms, p95 {lat['p95']:.0f} ms ({lat['n']} calls).",
                  ""]
    lat = summary["latency_ms"]
    lines.append(f"All observe() calls: median {lat['median']:.0f} ms, p95 {lat['p95']:.0f} ms ({lat['n']} calls, "
                 f"{s['workers']} worker(s)). Wall time {s['wall_time_s']:.0f} s.")
    return "\n".join(lines) + "\n"


# --- running ------------------------------------------------------------------------------------------------------

_worker: ViewEvaluator | None = None


def _init_worker(config_path: str, world_path: str, single_thread: bool) -> None:
    global _worker
    if single_thread:  # two processes on two cores: one thread each, not two fighting for both
        import cv2

        from agent.perception import models

        cv2.setNumThreads(1)
        models.SESSION_THREADS = 1  # read by onnx_session when the Perception's sessions are built
    from mocks.world import load_world

    _worker = ViewEvaluator(load_robot_config(config_path), load_world(world_path))


def _run_view(task: tuple[int, View, tuple[str, ...]]) -> tuple[int, list[dict[str, Any]]]:
    index, view, depths = task
    assert _worker is not None
    records = _worker.evaluate(view, depths)
    for r in records:
        r["view"] = index
    return index, records


def _results(tasks: list[tuple], workers: int, config_path: Path, world_path: Path) -> Iterator[tuple]:
    return evaluate(_run_view, tasks, workers, _init_worker, (str(config_path), str(world_path), workers > 1))


def run(*, config_path: Path = DEFAULT_ROBOT_CONFIG, world_path: Path = DEFAULT_WORLD, views: int = 300,
        seed: int = 0, depths: tuple[str, ...] = DEPTH_SOURCES, workers: int = 2,
        progress: bool = True) -> dict[str, Any]:
    """Evaluate the sample; returns the summary with its settings and every per-query record."""
    from mocks.world import load_world

    unknown = [d for d in depths if d not in DEPTH_SOURCES]
    if unknown or not depths:
        raise ConfigError("--depth", "", ",".join(depths), f"expected a comma list of {', '.join(DEPTH_SOURCES)}")
    if workers < 1:
        raise ConfigError("--workers", "", workers, "expected at least 1")
    cfg = load_robot_config(config_path)
    if cfg.camera.driver != "sim":
        raise ConfigError(str(config_path), "camera.driver", cfg.camera.driver, "the evaluation needs a 'sim' camera")
    world = load_world(world_path)
    sample = sample_views(world.start_nodes(), world.start_headings_rad(), views, seed)
    tasks = [(i, v, tuple(depths)) for i, v in enumerate(sample)]
    wall0 = time.perf_counter()
    done: dict[int, list[dict[str, Any]]] = {}
    for index, records in _results(tasks, min(workers, len(tasks)), config_path, world_path):
        done[index] = records
        if progress:
            _progress(len(done), len(tasks), time.perf_counter() - wall0)
    if progress:
        sys.stderr.write("\n")
    records = [r for i in sorted(done) for r in done[i]]
    summary = summarise(records)
    summary["settings"] = {"views": views, "seed": seed, "depths": list(depths), "workers": workers,
                           "config": str(config_path), "world": str(world_path), "normal_source": "fit",
                           "accept_score": cfg.agent.accept_score,
                           "min_visible_fraction": MIN_VISIBLE_FRACTION,
                           "min_legible_height_px": MIN_LEGIBLE_HEIGHT_PX,
                           "wall_time_s": time.perf_counter() - wall0}
    summary["records"] = records
    return summary


def _progress(done: int, total: int, elapsed_s: float) -> None:
    eta = elapsed_s / done * (total - done)
    sys.stderr.write(f"\rperception-eval: {done}/{total} views, {elapsed_s:.0f} s, ETA {eta:.0f} s ")
    sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agent.app.eval.perception_eval", description=__doc__.split("\n")[0])
    p.add_argument("--views", type=int, default=300, help="grid node x heading views sampled (default 300)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--depth", default=",".join(DEPTH_SOURCES), help="comma list of: sim, stereo")
    p.add_argument("--workers", type=int, default=2, help="processes, each with its own simulator and sessions")
    p.add_argument("--json", action="store_true", help="print the summary as JSON instead of Markdown")
    p.add_argument("--out", type=Path, help="folder for perception-eval.json (with every record) and .md")
    p.add_argument("--config", type=Path, default=DEFAULT_ROBOT_CONFIG)
    p.add_argument("--world", type=Path, default=DEFAULT_WORLD)
    a = p.parse_args(argv)
    try:
        result = run(config_path=a.config, world_path=a.world, views=a.views, seed=a.seed,
                     depths=tuple(d.strip() for d in a.depth.split(",") if d.strip()), workers=a.workers)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    report = markdown(result)
    summary = {k: v for k, v in result.items() if k != "records"}
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "perception-eval.json").write_text(json.dumps(result, indent=1))
        (a.out / "perception-eval.md").write_text(report)
    print(json.dumps(summary, indent=2) if a.json else report, end="" if not a.json else "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
