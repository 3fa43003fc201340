"""`gope --help` and `gope plan` answer at once: they import neither the config engine nor numpy nor the
perception stack; `gope config check` reads a config without numpy. Asserted on what is imported, not on a time,
so a loaded machine cannot make it flaky."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HEAVY = ("numpy", "cv2", "onnxruntime", "mcap", "yaml")


@pytest.mark.parametrize("argv", [["--help"], ["dry-run", "--help"],
                                  ["plan", "--bearing-deg", "20", "--z-depth", "6", "--normal=-0.8,0.6",
                                   "--height-ratio", "0.04"]])
def test_help_and_plan_import_nothing_heavy(argv):
    probe = ("import contextlib, io, json, sys\n"
             "from agent.app.cli import main\n"
             "out = io.StringIO()\n"
             "with contextlib.redirect_stdout(out):\n"
             "    try:\n"
             f"        main({argv!r})\n"
             "    except SystemExit:\n"
             "        pass\n"
             f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1]) == []


def test_config_check_reads_a_config_without_numpy_opencv_or_onnxruntime():
    probe = ("import json, sys\n"
             "from agent.app.cli import main\n"
             "main(['config', 'check', 'configs/robots/turtlebot3_burger.yaml'])\n"
             "print(json.dumps(sorted(m for m in ('numpy', 'cv2', 'onnxruntime', 'mcap') if m in sys.modules)))\n")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1]) == []
