"""The fault matrix, measured: every fault of mocks/hil.py injected mid-drive into a hardware-in-the-loop dry-run
on each emulated base, one run at a time (they are real time), with the fault-to-zero time read from the
emulator's own record of the wheels, the exit status, the stderr line and the log's last event.

    python -m agent.app.eval.fault_matrix [--json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from mocks.hil import FAULTS

START = ["--start=47.6,2.5,95", "--poi", "Lotte Tour"]


def run_one(base: str, fault: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        res = subprocess.run([sys.executable, "-m", "agent.app.cli", "dry-run", "--base", base, "--fault", fault,
                              "--json", "--out", tmp, *START], capture_output=True, text=True, timeout=300,
                             stdin=subprocess.DEVNULL)
        (folder,) = Path(tmp).glob("dry-run-*")
        result = json.loads((folder / "result.json").read_text())
        last = json.loads((folder / "events.jsonl").read_text().splitlines()[-1])["event"]
    return {"base": base, "fault": fault, "exit": res.returncode, "outcome": result["outcome"],
            "fault_to_zero_ms": result["fault"].get("fault_to_zero_ms"), "note": result["fault"].get("note", ""),
            "stderr_lines": len(res.stderr.strip().splitlines()), "traceback": "Traceback" in res.stderr,
            "last_event": last, "stderr": res.stderr.strip()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="one JSON list on stdout")
    args = parser.parse_args()
    rows = []
    for base, faults in FAULTS.items():
        for fault in faults:
            rows.append(run_one(base, fault))
            print(f"{base:9s} {fault:14s} exit {rows[-1]['exit']:3d}  {rows[-1]['outcome']:6s} "
                  f"zero after {rows[-1]['fault_to_zero_ms']} ms  {rows[-1]['last_event']}  {rows[-1]['note']}",
                  file=sys.stderr, flush=True)
    if args.json:
        json.dump(rows, sys.stdout, indent=2)
        return
    print("| base | fault | fault to zero | exit | outcome | log ends | stderr |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        zero = f"{r['fault_to_zero_ms']:.0f} ms" if r["fault_to_zero_ms"] is not None else r["note"]
        print(f"| {r['base']} | {r['fault']} | {zero} | {r['exit']} | {r['outcome']} | {r['last_event']} | "
              f"{r['stderr_lines']} line{'s' if r['stderr_lines'] != 1 else ''} |")


if __name__ == "__main__":
    main()
