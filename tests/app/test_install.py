"""A non-editable install (what `pip install .` or a wheel gives) has its configs and worlds and runs from anywhere."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_an_installed_copy_dry_runs_from_another_directory(tmp_path):
    target = tmp_path / "site"
    # The project alone (its dependencies are this venv's): what a wheel puts into site-packages.
    built = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                            "--target", str(target), str(REPO)], capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stderr[-2000:]
    assert (target / "configs" / "robots" / "sim.yaml").is_file()
    assert (target / "configs" / "worlds" / "kwanjeong_sim.yaml").is_file()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target)}
    where = subprocess.run([sys.executable, "-c", "import agent; print(agent.__file__)"], capture_output=True,
                           text=True, cwd=elsewhere, env=env, timeout=60)
    assert where.stdout.strip().startswith(str(target)), where.stdout  # the installed copy, not the checkout
    run = subprocess.run([sys.executable, "-m", "agent.app.cli", "dry-run", "--start=47.6,2.5,95", "--poi",
                          "Lotte Tour", "--no-record", "--json"], capture_output=True, text=True, cwd=elsewhere,
                         env=env, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(run.stdout)
    run_dir = elsewhere / result["run_dir"]  # relative to where it ran, unless absolute
    assert result["outcome"] == "done" and (run_dir / "result.json").is_file()
