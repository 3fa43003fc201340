"""`gope replay FOLDER`: a folder of recorded dry-runs summed up per POI, recorded beside replayed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from agent.app.cli import main
from agent.app.dry_run import dry_run
from agent.app.replay_folder import replay_folder
from agent.app.robot_config import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD

RUNS = (((47.6, 2.5, 95.0), 3),)  # a short episode facing Lotte Tour


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recordings")
    for start, seed in RUNS:
        result = dry_run(config_path=DEFAULT_ROBOT_CONFIG, world_path=DEFAULT_WORLD, poi="Lotte Tour", start=start,
                         depth=None, method=None, seed=seed, out_dir=out, echo=None)
        assert result.outcome == "done", result.reason
    return out


def _strict_share(results: list[dict]) -> float:
    """The strict criterion (1 m, 15°) written out here, independently of the benchmark's report code."""
    hits = [r["position_error_m"] <= 1.0 and r["heading_error_deg"] <= 15.0 for r in results]
    return 100.0 * sum(hits) / len(hits)


def test_with_the_runs_own_config_the_replayed_figures_are_the_recorded_ones(folder):
    results = [json.loads(p.read_text()) for p in sorted(folder.glob("*/result.json"))]
    out = replay_folder(folder, config_path=None, world_path=DEFAULT_WORLD)
    assert out["runs"] == out["runs_with_truth"] == len(RUNS) and out["pois"] == ["Lotte Tour"]
    assert out["looks_identical"] == out["looks"] > 0 and out["plans_identical"] == out["plans"] >= len(RUNS)
    rec, rep = out["recorded"]["per_poi"]["Lotte Tour"], out["replayed"]["per_poi"]["Lotte Tour"]
    assert rec["pair_count"] == len(RUNS)
    assert rec["distance_accuracy_strict"] == pytest.approx(_strict_share(results))
    assert rep == pytest.approx(rec)
    assert out["replayed"]["median_position_error_m"] == pytest.approx(out["recorded"]["median_position_error_m"],
                                                                       abs=1e-9)


def test_a_changed_planner_moves_the_predicted_landing(folder, tmp_path):
    data = yaml.safe_load(DEFAULT_ROBOT_CONFIG.read_text())
    data.setdefault("planner", {})["optimal_ratio"] = 0.14  # the viewpoint ~30 % nearer the sign than the truth's
    changed = tmp_path / "nearer.yaml"
    changed.write_text(yaml.safe_dump(data))
    out = replay_folder(folder, config_path=changed, world_path=DEFAULT_WORLD)
    assert out["looks_identical"] == out["looks"] and out["plans_identical"] == 0
    assert out["replayed"]["median_position_error_m"] > out["recorded"]["median_position_error_m"] + 0.5


def test_the_cli_reports_per_poi_and_skips_a_run_without_its_result(folder, tmp_path, capsys):
    copy = tmp_path / "runs"
    shutil.copytree(folder, copy)
    run = next(copy.iterdir())
    killed = copy / "zz-killed"
    shutil.copytree(run, killed)
    (killed / "result.json").unlink()  # as a SIGKILLed run leaves it
    assert main(["replay", str(copy)]) == 0
    out = capsys.readouterr().out
    assert "1 runs (1 with the simulator's truth)" in out and f"skipped {killed}" in out
    row = next(line for line in out.splitlines() if line.startswith("Lotte Tour"))
    assert row.split()[2] == "1"  # one run counted for the POI
