"""Measurement script (not a test): `gope dry-run` from seeded random starts, as a user would run it.

    python -m agent.app.eval.random_starts [--starts 100] [--workers 2] [--depth sim] [--json]

Each seed picks a random grid node and heading of the default world (agent.app.sim_starts.default_start) and lets the
agent choose the nearest POI, so unlike the benchmark the POI need not be in view at the start. For the `exact`
and `paper` methods it prints the share of runs whose final camera is within 1 m and 15°, and within the paper's
5 m and 60°, of the optimal viewpoint, and the outcomes.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import statistics
import sys
import time
from collections import Counter

_SIM = {}


def _episode(args: tuple[str, str, int]) -> dict:
    from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, load_robot_config
    from agent.app.dry_run import SimSetup, run_episode
    from agent.app.sim_starts import default_start
    from mocks.world import load_world

    method, depth, seed = args
    if (method, depth) not in _SIM:
        cfg = load_robot_config(DEFAULT_ROBOT_CONFIG).with_overrides(depth_source=depth, method=method)
        _SIM[(method, depth)] = SimSetup.build(cfg, load_world(DEFAULT_WORLD))
    sim = _SIM[(method, depth)]
    r = run_episode(sim, poi=None, start=default_start(sim.world, seed), seed=seed)
    return {k: getattr(r, k) for k in ("outcome", "reason", "poi", "position_error_m", "heading_error_deg")} | {
        "method": method, "seed": seed}


def _within(r: dict, metres: float, degrees: float) -> bool:
    return r["position_error_m"] is not None and r["position_error_m"] <= metres and r["heading_error_deg"] <= degrees


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--starts", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--depth", default="sim", choices=("sim", "stereo", "monocular"))
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    tasks = [(m, args.depth, s) for m in ("exact", "paper") for s in range(args.starts)]
    t0 = time.perf_counter()
    with multiprocessing.get_context("fork").Pool(args.workers) as pool:
        results = []
        for i, r in enumerate(pool.imap(_episode, tasks, chunksize=4)):
            results.append(r)
            print(f"\r{i + 1}/{len(tasks)} episodes", end="", file=sys.stderr)
    print(file=sys.stderr)
    summary = {"starts": args.starts, "depth": args.depth, "wall_time_s": round(time.perf_counter() - t0, 1)}
    for method in ("exact", "paper"):
        rs = [r for r in results if r["method"] == method]
        errors = [r["position_error_m"] for r in rs if r["position_error_m"] is not None]
        summary[method] = {
            "within_1m_15deg": sum(_within(r, 1.0, 15.0) for r in rs) / len(rs),
            "within_5m_60deg": sum(_within(r, 5.0, 60.0) for r in rs) / len(rs),
            "median_position_error_m": statistics.median(errors) if errors else None,
            "outcomes": dict(Counter(r["outcome"] for r in rs)),
            "failure_reasons": dict(Counter(r["reason"].split(":")[0][:60] for r in rs if r["outcome"] != "done")),
        }
    if args.json:
        json.dump(summary | {"runs": results}, sys.stdout, indent=2)
    else:
        print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
