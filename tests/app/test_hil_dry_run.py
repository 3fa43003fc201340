"""Hardware in the loop: the whole agent, in real time, through the real drivers on the byte-level emulators, as
`gope dry-run --base dynamixel|create2` runs it; and every fault of the matrix injected mid-drive.

Each fault must end with the wheels really at zero within 200 ms (read from the emulator's own record of the
wheels, not from what the driver believes), one line on stderr and no traceback, the documented exit status, and
an event log whose last event is the safe stop. Where nothing can stop the wheels (a Create 2 whose cable is
pulled has no watchdog) the message must say that the robot may still be moving.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

FAULT_START = ["--start=47.6,2.5,95", "--poi", "Lotte Tour"]  # in view of its sign, a 2.4 m drive to the viewpoint
MAX_FAULT_TO_ZERO_MS = 200.0


def _gope(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agent.app.cli", *args], capture_output=True, text=True, timeout=300,
                          cwd=cwd, stdin=subprocess.DEVNULL)


def _run_folder(out: Path) -> Path:
    (folder,) = out.glob("dry-run-*")
    return folder


def _events(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "events.jsonl").read_text().splitlines()]


def _one_clean_stderr_line(res: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in res.stderr + res.stdout, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    return lines[0]


# The whole agent in real time takes 15-30 s a base: the Create 2's full run is in the slow set, its real-time drive
# and hazard stop in the default one (the bump fault below). From the fault matrix's start: a short episode.
@pytest.mark.parametrize("base", ["dynamixel", pytest.param("create2", marks=pytest.mark.slow)])
def test_hil_dry_run_reaches_done_in_real_time(tmp_path, base):
    res = _gope("dry-run", "--base", base, "--start=47.6,2.5,95", "--poi", "Lotte Tour", "--json", "--out",
                str(tmp_path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    out = json.loads(res.stdout)
    assert out["outcome"] == "done" and out["base"] == base
    assert out["position_error_m"] < 0.5 and out["heading_error_deg"] < 5.0
    loop = out["executor_loop"]
    assert loop["loop_rate_hz"] > 45.0 and loop["worst_cycle_s"] < 0.1, loop  # 50 Hz in real time on real I/O
    events = _events(_run_folder(tmp_path))
    assert events[-1]["event"] == "safe_stop" and events[-1]["outcome"] == "done"


# (base, fault, exit status, outcome) — the documented exit statuses: 1 the run failed, 130 / 143 interrupted.
DEVICE_FAULTS = [
    ("dynamixel", "drop-replies"), ("dynamixel", "bad-crc"), ("dynamixel", "vanish"), ("dynamixel", "stall"),
    ("dynamixel", "hardware-error"),
    ("create2", "drop-replies"), ("create2", "bad-crc"), ("create2", "vanish"), ("create2", "stall"),
    ("create2", "mode-change"), ("create2", "bump"), ("create2", "wheel-drop"),
]
QUICK = {("create2", "bump")}  # in the default run; the whole matrix with -m slow


def _matrix(cases):
    return [pytest.param(*case, id="-".join(case), marks=() if case in QUICK else pytest.mark.slow)
            for case in cases]


@pytest.mark.parametrize("base, fault", _matrix(DEVICE_FAULTS))
def test_a_device_fault_mid_drive_stops_the_wheels_and_ends_failed(tmp_path, base, fault):
    res = _gope("dry-run", "--base", base, "--fault", fault, "--json", "--out", str(tmp_path), *FAULT_START,
                cwd=tmp_path)
    line = _one_clean_stderr_line(res)
    assert res.returncode == 1 and line.startswith("gope: dry-run failed: execution fault"), line
    out = json.loads(res.stdout)
    assert out["outcome"] == "failed" and out["fault"]["injected"], out["fault"]
    last = _events(_run_folder(tmp_path))[-1]
    if (base, fault) == ("create2", "vanish"):  # no watchdog: nothing can stop it, and the user is told so
        assert "may still be moving" in line
        assert last["event"] == "safe_stop_failed"
        assert "fault_to_zero_ms" not in out["fault"], out["fault"]
        return
    if fault == "vanish":  # the servos' own bus watchdog stops them, and the message says so
        assert "bus watchdog stops them" in line
        assert last["event"] == "safe_stop_failed"
    else:
        assert last["event"] == "safe_stop"
    assert out["fault"]["fault_to_zero_ms"] <= MAX_FAULT_TO_ZERO_MS, out["fault"]


HOST_FAULTS = [("dynamixel", "sigint"), ("dynamixel", "sigterm"), ("create2", "sigint"), ("create2", "sigterm")]


@pytest.mark.parametrize("base, fault", _matrix(HOST_FAULTS))
def test_a_signal_mid_drive_commands_zero_and_exits_with_its_status(tmp_path, base, fault):
    res = _gope("dry-run", "--base", base, "--fault", fault, "--json", "--out", str(tmp_path), *FAULT_START,
                cwd=tmp_path)
    line = _one_clean_stderr_line(res)
    assert res.returncode == {"sigint": 130, "sigterm": 143}[fault], res.stderr
    assert "motors commanded to zero" in line
    folder = _run_folder(tmp_path)
    result = json.loads((folder / "result.json").read_text())
    assert result["outcome"] == "failed" and result["fault"]["fault_to_zero_ms"] <= MAX_FAULT_TO_ZERO_MS
    last = _events(folder)[-1]
    assert last["event"] == "safe_stop" and last["outcome"] == "failed"


@pytest.mark.slow  # the default-start runs already re-arm a tripped watchdog after every perception step
@pytest.mark.parametrize("base", ["dynamixel", "create2"])
def test_a_150_ms_host_pause_mid_drive_does_not_end_the_run(tmp_path, base):
    """The servos' watchdog stops the wheels during the pause and the driver re-arms it (the Create 2 has none and
    drives on open loop for the pause); either way the run goes on to the viewpoint."""
    res = _gope("dry-run", "--base", base, "--fault", "pause", "--json", "--out", str(tmp_path), *FAULT_START,
                cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["outcome"] == "done" and out["position_error_m"] < 0.5
    if base == "dynamixel":
        assert out["fault"]["fault_to_zero_ms"] <= MAX_FAULT_TO_ZERO_MS, out["fault"]


@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), pytest.param(signal.SIGHUP, 129,
                                                                                  marks=pytest.mark.slow)])
def test_a_kill_from_outside_stops_the_robot_and_exits_with_its_status(tmp_path, signum, status):
    """As `kill`, a systemd stop or a closed SSH session does it: the signal from another process, mid-drive."""
    proc = subprocess.Popen([sys.executable, "-m", "agent.app.cli", "dry-run", "--base", "create2", "--out",
                             str(tmp_path), *FAULT_START], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp_path, stdin=subprocess.DEVNULL)
    try:
        for line in proc.stdout:
            if "[PLAN -> EXECUTE]" in line:
                break
        time.sleep(1.0)  # the first turn done, the drive under way
        proc.send_signal(signum)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == status, stderr
    assert "Traceback" not in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert f"terminated by {signal.Signals(signum).name}; motors commanded to zero" in stderr
    last = _events(_run_folder(tmp_path))[-1]
    assert last["event"] == "safe_stop" and last["outcome"] == "failed"
