"""`gope dry-run`, the README's main command, as a user runs it: defaults succeed, the JSON carries what scripts
read, the run folder has the images, the map and a log, and the process stays under 600 MB."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

REQUIRED_KEYS = {"outcome", "reason", "states", "commands", "final_pose", "optimal_viewpoint", "position_error_m",
                 "heading_error_deg", "poi_matched", "run_dir"}


def _dry_run(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.app.cli", "dry-run", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd, stdin=subprocess.DEVNULL)


# Runs the CLI and, on exit, writes the process's peak resident memory. VmHWM belongs to the exec'd image; the
# rusage maximum would also count the forking pytest process's memory.
_WITH_PEAK = """
import atexit, sys
def peak():
    line = next(l for l in open("/proc/self/status") if l.startswith("VmHWM"))
    open(sys.argv[1], "w").write(line.split()[1])
atexit.register(peak)
from agent.app.cli import main
sys.exit(main(sys.argv[2:]))
"""


def test_default_dry_run_succeeds_within_the_memory_budget(tmp_path):
    peak_file = tmp_path / "peak_kb"
    res = subprocess.run([sys.executable, "-c", _WITH_PEAK, str(peak_file), "dry-run", "--json", "--out",
                          str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                         stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stderr
    peak_mb = int(peak_file.read_text()) / 1024
    out = json.loads(res.stdout)
    assert REQUIRED_KEYS <= set(out)
    assert out["outcome"] == "done" and out["poi_matched"]
    assert out["states"][0] == "lost" and out["states"][-1] == "done"
    for c in out["commands"]:
        assert {"center_turn_deg", "turn1_deg", "distance_m", "turn2_deg", "text"} <= set(c)
    assert set(out["final_pose"]) == {"x", "y", "yaw_deg"}
    assert out["position_error_m"] < 1.0 and out["heading_error_deg"] < 15
    names = {p.name for p in Path(out["run_dir"]).iterdir()}
    assert {"start.png", "final.png", "map.png", "events.jsonl", "result.json"} <= names
    assert peak_mb < 600, f"peak resident memory {peak_mb:.0f} MB"


def test_same_seed_same_run(tmp_path):
    short = ("--start=47.6,2.5,95", "--poi", "Lotte Tour")  # a short episode: the seed drives noise and odometry
    a = json.loads(_dry_run("--json", "--seed", "4", *short, "--out", str(tmp_path / "a"), cwd=tmp_path).stdout)
    b = json.loads(_dry_run("--json", "--seed", "4", *short, "--out", str(tmp_path / "b"), cwd=tmp_path).stdout)
    for key in ("states", "commands", "final_pose", "position_error_m"):
        assert a[key] == b[key], key


def test_text_output_shows_transitions_and_guidance(tmp_path):
    res = _dry_run("--start=47.6,2.5,95", "--poi", "Lotte Tour", "--out", str(tmp_path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "[LOST -> SEARCH]" in res.stdout and "guidance: 1." in res.stdout and "run folder:" in res.stdout


def test_bad_start_and_unknown_poi_are_one_line_errors(tmp_path):
    for args, words in ((["--start", "999,0,0"], "walkable"), (["--poi", "Starbucks"], "known:"),
                        (["--start", "1,2"], "--start")):
        res = _dry_run(*args, "--out", str(tmp_path), cwd=tmp_path)
        assert res.returncode == 2 and words in res.stderr, res.stderr
        assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1
