"""`gope bench viewpoint`: the paper's evaluation protocol on the simulated street, the paper's method beside ours.

Test set, as the paper's: every start node x heading x POI where the POI's sign is at least partly visible from the
start camera pose (renderer truth, base pose composed with the mount) and the text detector finds a box overlapping
the sign's visible box. A pair's index is its place among all node x heading x POI candidates, so it does not depend
on which pairs a sample holds. Evaluating a view takes one render and one detection; the per-view answers are cached
in the output folder under a key that hashes the world file, the camera and perception settings, the model files'
pins and the renderer and detector code, so a second run reuses them. `--limit N` walks a seeded permutation of the
candidates and keeps the first N that are pairs (a uniform sample of the test set), evaluating only the views it
needs.

Variants (`select_variants`):
- paper/monocular: method paper, the emulated monocular net's depth, the emulated normal net, no closed-loop
  re-planning (the paper has none);
- exact/monocular: our method on the same inputs, with the full agent;
- exact/stereo: our method on the simulated stereo camera's depth, normals fitted from depth, the full agent;
- exact/geometric: our method with no depth at all: the facade's vanishing lines for the normal, the board height
  (the world's, as a POI's `sign_height_m`) and the ground line for the scale.
`--method` keeps that method's variants; `--depth X` replaces the depth sources by X (normals from the emulated net
for monocular, fitted from depth, or the geometric source's own). `--no-board-heights` withholds the boards'
heights from every variant (a camera-only robot whose signs were never measured: the geometric source then scales
by the ground line and PLAN's measuring leg; keys get a `/no-board-heights` part). `--ablation` adds Table 2's three ablations on the configuration of
the first selected variant (paper/monocular unless --method exact).

Each pair runs the whole agent (`run_episode`) on the mock base and camera with the target named, seeded with
seed + pair index: a pair's result depends on the seed only, not on the sample, the worker count or the order.
Workers are spawned processes, each with one SimSetup per variant built once; all variants of a pair run in the same
worker, which reads each frame they share only once (`_FrameMemo`). With more than one worker, OpenCV and the ONNX
sessions use one thread each.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

import numpy as np

from agent.app.episode import EpisodeResult
from agent.app.eval import bench_report
from agent.kernel.config_error import ConfigError
from agent.config import RobotConfig
from agent.app.robot_config import display_path, load_robot_config
from agent.app.sim_starts import START_FRAME_INDEX, view_pois
from agent.state_machine import AgentOptions
from mocks.world import World, load_world

# geometric: the normal from the facade's vanishing lines, which the source measures itself
NORMALS_FOR_DEPTH = {"monocular": "sim", "stereo": "fit", "sim": "fit", "geometric": "fit"}
DEFAULT_DEPTHS = {"paper": ("monocular",), "exact": ("monocular", "stereo", "geometric")}
ABLATIONS = {"no-centralisation": {"centralize": False}, "no-rotation": {"rotate": False},
             "no-translation": {"translate": False}}
TEST_SET_VERSION = "1"  # bump when what makes a view qualify changes outside the hashed inputs
MAX_SEED = 2 ** 32  # the mock camera's seed range


# --- variants ---------------------------------------------------------------------------------------------------

NOISY_NORMALS_VERIFY_DEG = 20.0


@dataclass(frozen=True)
class Variant:
    """One configuration of the agent: planning method, depth and normal sources, agent switches."""

    method: str
    depth: str
    normal_source: str
    options: AgentOptions
    ablation: str | None = None
    board_heights: bool = True  # the POIs carry their boards' heights

    @property
    def key(self) -> str:
        parts = [self.method, self.depth] + ([] if self.board_heights else ["no-board-heights"])
        return "/".join(parts + ([self.ablation] if self.ablation else []))

    def robot_config(self, cfg: RobotConfig) -> RobotConfig:
        new = cfg.with_overrides(depth_source=self.depth, method=self.method)
        # the vanishing lines rival a fitted normal only (a normal net, emulated or not, gives its own)
        new = replace(new, perception=replace(new.perception, normal_source=self.normal_source, vanishing_normals=(
            new.perception.vanishing_normals and self.normal_source == "fit")))
        if self.normal_source == "sim":  # the emulated normal net errs ~15°: VERIFY cannot judge the angle finer
            new = replace(new, agent=replace(new.agent, verify_normal_tolerance_deg=NOISY_NORMALS_VERIFY_DEG))
        object.__setattr__(new, "source", cfg.source)
        return new

    def as_dict(self) -> dict[str, Any]:
        return {"key": self.key, "method": self.method, "depth": self.depth, "normal_source": self.normal_source,
                "refine": self.options.refine, "options": asdict(self.options), "ablation": self.ablation,
                "board_heights": self.board_heights}


def _variant(method: str, depth: str) -> Variant:
    return Variant(method, depth, NORMALS_FOR_DEPTH[depth], AgentOptions(refine=method == "exact"))


def select_variants(method: str, depth: str | None, ablation: bool, board_heights: bool = True) -> list[Variant]:
    """The variants a `gope bench viewpoint` invocation runs (see the module docstring)."""
    if method not in ("both", "paper", "exact"):
        raise ConfigError("--method", "", method, "expected exact, paper or both")
    if depth is not None and depth not in NORMALS_FOR_DEPTH:
        raise ConfigError("--depth", "", depth, f"expected one of {', '.join(NORMALS_FOR_DEPTH)}")
    methods = ("paper", "exact") if method == "both" else (method,)
    variants = [replace(_variant(m, d), board_heights=board_heights)
                for m in methods for d in ((depth,) if depth else DEFAULT_DEPTHS[m])]
    if ablation:
        base = variants[0]
        variants += [replace(base, options=replace(base.options, **switches), ablation=name)
                     for name, switches in ABLATIONS.items()]
    return variants


# --- the test set -----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Pair:
    """A start pose (base, world frame) and a target POI. `index` orders all node x heading x POI candidates."""

    index: int
    poi: str
    node: int
    heading: int
    start: tuple[float, float, float]
    visible_fraction: float


class Candidates:
    """All node x heading x POI candidates of a world: view = node x heading, index = view x POI."""

    def __init__(self, world: World) -> None:
        self.nodes = world.start_nodes()
        self.headings = world.start_headings_rad()
        self.pois = [s.name for s in world.pois()]
        self.views = len(self.nodes) * len(self.headings)
        self.count = self.views * len(self.pois)

    def start(self, view: int) -> tuple[float, float, float]:
        x, y = self.nodes[view // len(self.headings)]
        return x, y, self.headings[view % len(self.headings)]

    def pair(self, index: int, view_pois: dict[str, float]) -> Pair | None:
        """The candidate as a pair, or None when its POI does not qualify in its view."""
        view, p = divmod(index, len(self.pois))
        poi = self.pois[p]
        if poi not in view_pois:
            return None
        return Pair(index, poi, view // len(self.headings), view % len(self.headings), self.start(view),
                    view_pois[poi])


def test_set_key(world_path: Path, cfg: RobotConfig) -> str:
    """Hash of everything that decides which views qualify."""
    from agent.perception import models, text_detection
    from mocks import renderer, textures

    h = hashlib.sha256(TEST_SET_VERSION.encode())
    h.update(Path(world_path).read_bytes())
    h.update(repr((cfg.camera, cfg.perception, models.MODEL_FILES, START_FRAME_INDEX)).encode())
    for module in (renderer, textures, text_detection):
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()[:20]


class ViewCache:
    """Per-view answers of `view_pois`, kept in a JSON file named by the test-set key."""

    def __init__(self, out_dir: Path, key: str) -> None:
        self.path = out_dir / f"testset-{key}.json"
        self.key = key
        self.views: dict[int, dict[str, float]] = {}
        if self.path.is_file():
            data = json.loads(self.path.read_text())
            if data.get("key") == key:
                self.views = {int(k): v for k, v in data["views"].items()}
        self.loaded = len(self.views)

    def save(self) -> None:
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"key": self.key, "views": {str(k): v for k, v in sorted(self.views.items())}}))
        tmp.replace(self.path)


def select_pairs(candidates: Candidates, cache: ViewCache, evaluate: Callable[[list[int]], None],
                 limit: int | None, seed: int) -> list[Pair]:
    """The test set (limit None) or a seeded uniform sample of `limit` of its pairs, in index order.
    `evaluate(views)` fills `cache.views` for views not in it yet."""
    if limit is None:
        evaluate([v for v in range(candidates.views) if v not in cache.views])
        pairs = (candidates.pair(i, cache.views[i // len(candidates.pois)]) for i in range(candidates.count))
        return [p for p in pairs if p is not None]
    order = np.random.default_rng(seed).permutation(candidates.count)
    chosen: list[Pair] = []
    scanned = 0
    while len(chosen) < limit and scanned < len(order):
        hit_rate = len(chosen) / scanned if scanned and chosen else 0.25
        batch = order[scanned:scanned + max(8, math.ceil(1.25 * (limit - len(chosen)) / hit_rate))]
        views = sorted({int(i) // len(candidates.pois) for i in batch})
        evaluate([v for v in views if v not in cache.views])
        for i in batch:
            scanned += 1
            pair = candidates.pair(int(i), cache.views[int(i) // len(candidates.pois)])
            if pair is not None:
                chosen.append(pair)
                if len(chosen) == limit:
                    break
    return sorted(chosen, key=lambda p: p.index)


# --- workers ----------------------------------------------------------------------------------------------------

class _FrameMemo:
    """Text detection and recognition of colour images already seen during the current pair.

    A pair's variants start from the same pose with the same seed, so they see identical frames until their plans
    differ: the first view, and every view of a search that never finds the POI. Detection and recognition depend
    on the colour image only, so each such frame is read once per pair and the answer reused (same boxes, same
    text); depth, matching and measurement still run per variant. Cleared between pairs."""

    def __init__(self) -> None:
        self._table: dict[tuple, list] = {}
        self.hits = 0

    def clear(self) -> None:
        self._table.clear()

    def wrap(self, perception) -> None:
        detect, recognize = perception.detector.detect, perception.recognizer.recognize
        perception.detector.detect = lambda image, scales, multiscale=None: self._get(
            ("detect", _digest(image), tuple(scales), multiscale), lambda: detect(image, scales, multiscale=multiscale))
        perception.recognizer.recognize = lambda image, boxes: self._get(
            ("recognize", _digest(image), tuple(b.quad.tobytes() for b in boxes)), lambda: recognize(image, boxes))

    def _get(self, key: tuple, compute: Callable[[], list]) -> list:
        if key in self._table:
            self.hits += 1
        else:
            self._table[key] = compute()
        return list(self._table[key])


def _digest(image: np.ndarray) -> bytes:
    return hashlib.blake2b(np.ascontiguousarray(image).data, digest_size=16).digest() + repr(image.shape).encode()


class _StepLatency:
    """Keeps each perception step's latency (the sum of its stage timings) while an episode runs; steps that
    reused a memoised reading are left out, so the numbers are those of perception doing all its work."""

    def __init__(self, perception, memo: _FrameMemo) -> None:
        self.samples: list[float] = []
        inner = perception.observe

        def observe(frame, poi, **options):
            hits = memo.hits
            sighting = inner(frame, poi, **options)
            if memo.hits == hits:
                t = sighting.timings_ms
                self.samples.append(float(t["total"] if "total" in t else sum(t.values())))
            return sighting

        perception.observe = observe


class _Worker:
    """One process's simulator: one SimSetup per variant, built on first use (they share the scene and
    templates, which depend on the world and camera only), reused for every task."""

    def __init__(self, config_path: Path, world_path: Path, variants: list[Variant], single_thread: bool) -> None:
        if single_thread:
            import cv2

            from agent.perception import models

            cv2.setNumThreads(1)
            models.SESSION_THREADS = 1  # Perception has no thread setting: its sessions read this when built
        self.cfg = load_robot_config(config_path)
        self.world = load_world(world_path)
        self.variants = variants
        self._setups: dict[str, Any] = {}
        self._latency: dict[str, _StepLatency] = {}
        self._memo = _FrameMemo()

    def setup(self, variant: Variant):
        key = variant.key
        if key not in self._setups:
            from agent.app.assembly import make_perception
            from agent.app.dry_run import SimSetup

            cfg = variant.robot_config(self.cfg)
            if self._setups:
                first = next(iter(self._setups.values()))
                sim = replace(first, cfg=cfg, perception=make_perception(
                    cfg, simulated=True, known_names=[p.text for p in first.pois.values()]))
            else:
                sim = SimSetup.build(cfg, self.world)
            if not variant.board_heights:
                sim = sim.without_board_heights()
            self._memo.wrap(sim.perception)
            self._latency[key] = _StepLatency(sim.perception, self._memo)
            self._setups[key] = sim
        return self._setups[key]

    def run(self, task: tuple) -> tuple:
        """("view", view, start) -> ("view", view, qualifying POIs); ("pair", pair, seed) -> ("pair", index,
        {variant key: result}), every variant run on the pair in turn."""
        self._memo.clear()
        if task[0] == "view":
            _, view, start = task
            return "view", view, view_pois(self.setup(self.variants[0]), start)
        _, pair, seed = task
        return "pair", pair.index, {v.key: self.episode(v, pair, seed) for v in self.variants}

    def episode(self, variant: Variant, pair: Pair, seed: int) -> dict[str, Any]:
        from agent.app.dry_run import run_episode

        sim = self.setup(variant)
        latency = self._latency[variant.key]
        latency.samples.clear()
        cpu0 = time.process_time()
        try:
            result = run_episode(sim, poi=pair.poi, start=pair.start, seed=seed, options=variant.options)
        except Exception as exc:  # a crash is this pair's result, not the end of the benchmark
            result = EpisodeResult.crashed(exc, poi=pair.poi, seed=seed, depth=variant.depth, method=variant.method,
                                           start=pair.start)
        return _compact(result) | {"pair": pair.index, "node": pair.node, "heading": pair.heading,
                                   "start_visible_fraction": pair.visible_fraction,
                                   "perception_step_ms": list(latency.samples),
                                   "cpu_time_s": time.process_time() - cpu0}


def _compact(result: EpisodeResult) -> dict[str, Any]:
    """The episode's result with each execution reduced to its outcome and timing (no per-primitive detail)."""
    keep = ("ok", "fault", "duration_s", "cycles", "loop_rate_hz", "overruns")
    out = {k: v for k, v in result.as_dict().items() if k not in ("perception_ms", "run_dir")}
    out["executions"] = [{k: e.get(k) for k in keep} for e in result.executions]
    return out


_WORKER: _Worker | None = None


def _init_worker(*args) -> None:
    global _WORKER
    _WORKER = _Worker(*args)


def _run_task(task: tuple) -> tuple:
    assert _WORKER is not None, "worker not initialised"
    return _WORKER.run(task)


@contextmanager
def _pool(workers: int, init_args: tuple) -> Iterator[Callable[[Iterable[tuple]], Iterator[tuple]]]:
    """A task runner: in this process for one worker, else spawned processes (results in completion order)."""
    if workers == 1:
        worker = _Worker(*init_args)
        yield lambda tasks: map(worker.run, tasks)
        return
    with multiprocessing.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=init_args) as pool:
        yield lambda tasks: pool.imap_unordered(_run_task, tasks, chunksize=1)


# --- progress ---------------------------------------------------------------------------------------------------

class Progress:
    """`label done/total rate ETA` on one stderr line, redrawn at most a few times a second."""

    def __init__(self, label: str, total: int, enabled: bool, unit: str = "") -> None:
        self.label, self.total, self.enabled, self.unit = label, total, enabled, unit
        self.done = 0
        self.start = self._last = time.perf_counter()
        if enabled:
            self._draw()

    def advance(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if self.enabled and (now - self._last >= 0.25 or self.done >= self.total):
            self._last = now
            self._draw()

    def close(self) -> None:
        if self.enabled:
            self._draw()
            sys.stderr.write("\n")
            sys.stderr.flush()

    def _draw(self) -> None:
        elapsed = time.perf_counter() - self.start
        rate = self.done / elapsed if elapsed > 0 else 0.0
        filled = int(20 * self.done / self.total) if self.total else 20
        eta = _clock((self.total - self.done) / rate) if rate > 0 else "?"
        sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (20 - filled)}] {self.done}/{self.total} "
                         f"{self.unit}{rate:.2f}/s elapsed {_clock(elapsed)} ETA {eta}   ")
        sys.stderr.flush()


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


# --- the benchmark ----------------------------------------------------------------------------------------------

def run_viewpoint_bench(*, world_path: Path, config_path: Path, method: str, depth: str | None, ablation: bool,
                        limit: int | None, workers: int, seed: int, out_dir: Path, progress: bool,
                        board_heights: bool = True) -> dict[str, Any]:
    """Build (or load) the test set, run every selected variant on every pair, write report.json, report.md and
    plot.png into `out_dir`, and return the report."""
    if limit is not None and limit < 1:
        raise ConfigError("--limit", "", limit, "must be at least 1 (leave it out for the full test set)")
    if workers < 1:
        raise ConfigError("--workers", "", workers, "must be at least 1")
    if not 0 <= seed < MAX_SEED:
        raise ConfigError("--seed", "", seed, f"must be in [0, {MAX_SEED})")
    t0 = time.perf_counter()
    variants = select_variants(method, depth, ablation, board_heights)
    cfg = load_robot_config(config_path)
    world = load_world(world_path)
    candidates = Candidates(world)
    if seed + candidates.count > MAX_SEED:
        raise ConfigError("--seed", "", seed, f"seed + pair index must stay below {MAX_SEED}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cache = ViewCache(out_dir, test_set_key(world_path, cfg))
    init_args = (Path(config_path), Path(world_path), variants, workers > 1)
    with _pool(workers, init_args) as run_tasks:
        def evaluate(views: list[int]) -> None:
            if not views:
                return
            bar = Progress("test set: views", len(views), progress)
            for _, view, found in run_tasks(("view", v, candidates.start(v)) for v in views):
                cache.views[view] = found
                bar.advance()
            bar.close()
            cache.save()

        pairs = select_pairs(candidates, cache, evaluate, limit, seed)
        t_pairs = time.perf_counter()
        results: dict[str, dict[int, dict[str, Any]]] = {v.key: {} for v in variants}
        bar = Progress("episodes", len(pairs) * len(variants), progress)
        for _, index, by_variant in run_tasks(("pair", p, seed + p.index) for p in pairs):
            for key, result in by_variant.items():
                results[key][index] = result
            bar.advance(len(by_variant))
        bar.close()
    t_end = time.perf_counter()
    report = _report(cfg, world, candidates, cache, variants, pairs, results, limit, workers, seed,
                     dict(world_path=world_path, config_path=config_path, method=method, depth=depth,
                          ablation=ablation, limit=limit, workers=workers, seed=seed, out_dir=out_dir,
                          board_heights=board_heights),
                     dict(test_set_s=t_pairs - t0, episodes_wall_s=t_end - t_pairs, wall_time_s=t_end - t0,
                          episodes=len(pairs) * len(variants)))
    (out_dir / "report.json").write_text(json.dumps(report, indent=1))
    (out_dir / "report.md").write_text(bench_report.markdown(report))
    bench_report.plot(report, world, out_dir / "plot.png")
    return report


def _report(cfg: RobotConfig, world: World, candidates: Candidates, cache: ViewCache, variants: list[Variant],
            pairs: list[Pair], results: dict[str, dict[int, dict[str, Any]]], limit: int | None, workers: int,
            seed: int, args: dict[str, Any], times: dict[str, float]) -> dict[str, Any]:
    from agent.app.assembly import camera_intrinsics
    from mocks.world import optimal_viewpoint

    k = camera_intrinsics(cfg)
    optimal_poses = {}
    for sign in world.pois():
        x, y, yaw = optimal_viewpoint(sign, k.fy, k.height, cfg.planner.optimal_ratio)
        optimal_poses[sign.name] = {"x": x, "y": y, "yaw_deg": math.degrees(yaw)}
    complete = len(cache.views) == candidates.views
    full_count = (sum(p is not None for p in (candidates.pair(i, cache.views[i // len(candidates.pois)])
                                              for i in range(candidates.count))) if complete else None)
    variant_reports = {}
    for v in variants:
        mine = [results[v.key][p.index] for p in pairs]
        variant_reports[v.key] = {"variant": v.as_dict(), "method": v.method, "depth": v.depth,
                                  **bench_report.summarise(mine, candidates.pois),
                                  "speed": bench_report.speed(mine), "by_start": bench_report.by_start(mine, optimal_poses),
                                  "pairs": mine}
    episodes_s = times["episodes_wall_s"]
    cpu_per_pair = sum(v["speed"]["episode_cpu_s_mean"] or 0.0 for v in variant_reports.values())
    return {
        "command": _command(**args), "seed": seed, "workers": workers, "limited": limit is not None,
        "pairs": len(pairs), "test_set_pairs": full_count, "pois": candidates.pois,
        "optimal_viewpoints": optimal_poses,
        "test_set": {"candidates": candidates.count, "views": candidates.views, "views_cached": len(cache.views),
                     "cache": str(cache.path), "pairs_per_poi": {n: sum(p.poi == n for p in pairs)
                                                                 for n in candidates.pois}},
        "criteria": {c.name: {"position_m": c.position_m, "heading_deg": c.heading_deg} for c in
                     (bench_report.PAPER_CRITERION, bench_report.STRICT_CRITERION)},
        "speed": {**times, "episodes_per_s": times["episodes"] / episodes_s if episodes_s > 0 else None,
                  "cpu_s_per_pair": cpu_per_pair,
                  # the full test set's episodes from this run's CPU time per pair, the workers on separate cores
                  "estimated_full_run_s": cpu_per_pair * full_count / workers if full_count else None,
                  "views_evaluated": len(cache.views) - cache.loaded, "views_from_cache": cache.loaded},
        "variants": variant_reports,
    }


def _command(*, world_path, config_path, method, depth, ablation, limit, workers, seed, out_dir,
             board_heights) -> str:
    parts = ["gope bench viewpoint", f"--world {display_path(world_path)}", f"--config {display_path(config_path)}",
             f"--method {method}"]
    parts += [f"--depth {depth}"] * (depth is not None) + ["--ablation"] * ablation
    parts += ["--no-board-heights"] * (not board_heights)
    parts += [f"--limit {limit}"] * (limit is not None)
    return " ".join(parts + [f"--workers {workers}", f"--seed {seed}", f"--out {out_dir}"])
