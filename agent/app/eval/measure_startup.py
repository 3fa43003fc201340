"""Start-up benchmark (not a test): `python -m agent.app.eval.measure_startup [--repeats N] [--json]`.

How long the commands a person types first take, each run as a fresh process the way a shell runs it (the `gope`
script beside this interpreter): `gope --help`, `gope plan`, `gope config check` on every shipped robot config, and
the default `gope dry-run` (recording included), whose first run on a cold cache builds the street's textures and
is timed apart. The interpreter's own start (`python -c pass`) is the floor every command pays. Wall and CPU time
(user + system of the process) are reported as medians; on a busy machine the wall time grows, the CPU time less.
Byte-compiled modules are assumed (an installed package has them; `python -m compileall` for a checkout whose
environment sets PYTHONDONTWRITEBYTECODE).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from configs import ROBOT_CONFIG_DIR

PLAN = ["plan", "--bearing-deg", "20", "--z-depth", "6", "--normal=-0.8,0.6", "--height-ratio", "0.04"]


def timed(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall s, CPU s) of one run of `argv`; a failing command is an error, not a time."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    done = subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} exited {done.returncode}: {done.stderr.decode()[-300:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def measure(name: str, argv: list[str], repeats: int, env: dict[str, str]) -> dict[str, object]:
    runs = [timed(argv, env) for _ in range(repeats)]
    row = {"command": name, "runs": repeats, "wall_s": statistics.median(w for w, _ in runs),
           "cpu_s": statistics.median(c for _, c in runs), "wall_min_s": min(w for w, _ in runs)}
    print(f"{name:58s} wall {row['wall_s'] * 1e3:6.0f} ms  cpu {row['cpu_s'] * 1e3:6.0f} ms  "
          f"(min wall {row['wall_min_s'] * 1e3:.0f} ms, {repeats} runs)", file=sys.stderr)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=11, help="runs of each quick command (default 11)")
    parser.add_argument("--dry-runs", type=int, default=3,
                        help="warm runs of the default dry-run (default 3; 0: no dry-run at all)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object on stdout")
    args = parser.parse_args(argv)
    gope = Path(sys.executable).with_name("gope")
    if not gope.is_file():
        print(f"error: no `gope` script beside {sys.executable}: install the project (pip install -e .)",
              file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="gope-startup-") as tmp:
        # a cache of its own: the first dry-run is the one a new user meets
        env = {**os.environ, "GOPE_CACHE_DIR": str(Path(tmp) / "cache")}
        rows.append(measure("python -c pass", [sys.executable, "-c", "pass"], args.repeats, env))
        rows.append(measure("gope --help", [str(gope), "--help"], args.repeats, env))
        rows.append(measure("gope " + " ".join(PLAN), [str(gope), *PLAN], args.repeats, env))
        for config in sorted(ROBOT_CONFIG_DIR.glob("*.yaml")):
            rows.append(measure(f"gope config check configs/robots/{config.name}",
                                [str(gope), "config", "check", str(config)], args.repeats, env))
        if args.dry_runs > 0:
            dry_run = [str(gope), "dry-run", "--out", str(Path(tmp) / "run")]
            rows.append(measure("gope dry-run (first run: cold texture cache)", dry_run, 1, env))
            rows.append(measure("gope dry-run", dry_run, args.dry_runs, env))
    if args.json:
        print(json.dumps({"rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
