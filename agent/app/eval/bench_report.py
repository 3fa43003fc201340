"""What the viewpoint benchmark says: metrics from per-pair results (pure functions), the Markdown report and the plot.

A per-pair result is the dict `agent.app.dry_run.run_episode` returns (plus the pair's fields added by agent.app.eval.bench).
Accuracies are percentages. A tolerance is inclusive: an error of exactly 5.0 m (or 60.0°) is within the paper's
criterion. The paper's mean accuracy is the mean of its per-POI accuracies ("mean ACC"); the pooled share over all
pairs is given beside it.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

import cv2
import numpy as np

Result = dict[str, Any]


@dataclass(frozen=True)
class Criterion:
    """The final camera is within `position_m` of the optimal viewpoint AND its heading within `heading_deg`."""

    name: str
    position_m: float
    heading_deg: float


PAPER_CRITERION = Criterion("paper", 5.0, 60.0)
STRICT_CRITERION = Criterion("strict", 1.0, 15.0)
TEMPLATE_ACCEPT_SCORE = 0.5  # the paper's template-matching threshold

PAPER_POIS = ("Frangcors Fancy", "CU", "Hugh Gimbap", "Lotteria", "Paris Baguette", "Cafe Pascucci", "Lotte Tour")
# The paper's Table 1 and Table 2 (percent, per POI in PAPER_POIS order, then the mean).
PAPER_DISTANCE = (85.8, 93.6, 89.6, 78.4, 68.2, 82.0, 75.3, 81.8)
PAPER_TEMPLATE = (97.2, 98.8, 36.0, 63.5, 79.3, 91.2, 31.6, 70.9)
PAPER_ABLATIONS = {
    "no-centralisation": (81.0, 91.2, 88.4, 79.5, 68.5, 79.0, 74.7, 80.3),
    "no-rotation": (76.8, 90.7, 82.9, 60.3, 53.9, 69.5, 51.9, 69.3),
    "no-translation": (46.0, 71.5, 65.9, 35.2, 37.2, 42.6, 44.3, 49.0),
}


# --- per-pair flags ---------------------------------------------------------------------------------------------

def reached(result: Result, criterion: Criterion) -> bool:
    """Did the final camera pose meet the criterion? A pair without errors (the episode crashed) did not."""
    pos, head = result.get("position_error_m"), result.get("heading_error_deg")
    return pos is not None and head is not None and pos <= criterion.position_m and head <= criterion.heading_deg


def template_matched(result: Result) -> bool:
    """The POI matched with a score of at least 0.5 at the final pose."""
    score = result.get("final_score")
    return score is not None and score >= TEMPLATE_ACCEPT_SCORE


# --- summaries --------------------------------------------------------------------------------------------------

def percent(flags: Sequence[bool]) -> float | None:
    return 100.0 * sum(flags) / len(flags) if flags else None


def median(values: Iterable[float | None]) -> float | None:
    kept = [float(v) for v in values if v is not None]
    return float(np.median(kept)) if kept else None


def quantile(values: Iterable[float | None], q: float) -> float | None:
    kept = [float(v) for v in values if v is not None]
    return float(np.quantile(kept, q)) if kept else None


METRICS = {
    "distance_accuracy_paper": lambda r: reached(r, PAPER_CRITERION),
    "distance_accuracy_strict": lambda r: reached(r, STRICT_CRITERION),
    "template_accuracy": template_matched,
}


def summarise(results: Sequence[Result], pois: Sequence[str]) -> dict[str, Any]:
    """Accuracies per POI (Table 1), their mean over the POIs that have pairs, the pooled share, median errors,
    outcomes and the commonest failure reasons."""
    per_poi: dict[str, dict[str, Any]] = {}
    for poi in pois:
        mine = [r for r in results if r["poi"] == poi]
        per_poi[poi] = {"pair_count": len(mine), **{name: percent([flag(r) for r in mine])
                                               for name, flag in METRICS.items()}}
    summary: dict[str, Any] = {"pair_count": len(results)}
    for name, flag in METRICS.items():
        values = [p[name] for p in per_poi.values() if p[name] is not None]
        summary[name] = float(np.mean(values)) if values else None
        summary[name + "_pooled"] = percent([flag(r) for r in results])
    summary.update(
        median_position_error_m=median(r.get("position_error_m") for r in results),
        median_heading_error_deg=median(r.get("heading_error_deg") for r in results),
        median_relocalisation_error_m=median(r.get("relocalisation_error_m") for r in results),
        outcomes=dict(Counter(r["outcome"] for r in results)),
        measuring_legs=sum(r.get("measuring_legs", 0) for r in results),
        outcome_truth=outcome_truth(results),
        collisions=collisions(results),
        failure_reasons=failure_reasons(results),
        per_poi=per_poi,
    )
    return summary


def outcome_truth(results: Sequence[Result]) -> dict[str, Any]:
    """What the agent said against where it ended (strict criterion): DONE and there, DONE and not there, FAILED
    and there, FAILED and not there (crashed episodes count as FAILED); DONE precision is the share of DONE that
    are there, and FAILED-but-there a share of all pairs. The agent acts on its outcome, so both errors matter."""
    done = [reached(r, STRICT_CRITERION) for r in results if r["outcome"] == "done"]
    failed = [reached(r, STRICT_CRITERION) for r in results if r["outcome"] != "done"]
    return {"done_there": sum(done), "done_not_there": len(done) - sum(done),
            "failed_there": sum(failed), "failed_not_there": len(failed) - sum(failed),
            "done_precision": percent(done),
            "failed_there_share": 100.0 * sum(failed) / len(results) if results else None}


def collisions(results: Sequence[Result]) -> dict[str, int] | None:
    """Pairs whose true path ran into a facade or an occluder (the mock base drives on through it), and how many
    of those still count as reaching the viewpoint by the paper's criterion; None for results without the check."""
    if not any("collision" in r for r in results):
        return None
    hit = [r for r in results if r.get("collision")]
    return {"pairs": len(hit), "reached_paper": sum(reached(r, PAPER_CRITERION) for r in hit)}


def failure_reasons(results: Sequence[Result], top: int = 8) -> list[dict[str, Any]]:
    """Why pairs missed the paper's criterion: the agent's outcome and reason with the POI's name and numbers
    masked, commonest first.
    An outcome 'done' here means the agent verified a view that is not the optimal one."""
    keys = Counter(f"{r['outcome']}: {_mask_numbers((r.get('reason') or '').replace(r['poi'], 'POI'))}".rstrip(": ")
                   for r in results if not reached(r, PAPER_CRITERION))
    return [{"reason": k, "pairs": n} for k, n in keys.most_common(top)]


def _mask_numbers(text: str) -> str:
    return re.sub(r"[-+]?\d+(\.\d+)?", "#", text)


def speed(results: Sequence[Result]) -> dict[str, Any]:
    """Perception-step latency over all observations, the executor's loop rate over all executions, episode time."""
    steps = [ms for r in results for ms in r.get("perception_step_ms", [])]
    rates = [e["loop_rate_hz"] for r in results for e in r.get("executions", []) if e.get("loop_rate_hz")]
    return {"observations": len(steps), "perception_step_ms_median": median(steps),
            "perception_step_ms_p95": quantile(steps, 0.95), "executions": len(rates),
            "loop_rate_hz_median": median(rates),
            "episode_wall_s_median": median(r.get("wall_time_s") for r in results),
            "episode_cpu_s_mean": _mean(r.get("cpu_time_s") for r in results)}


# Where the misses are: the start's distance to the optimal viewpoint and the sign's visible share at the start.
START_DISTANCE_EDGES_M = (5.0, 10.0, 15.0)
START_VISIBILITY_EDGES = (0.5, 0.999)
START_VISIBILITY_LABELS = ("< 50 %", ">= 50 %, not whole", "whole sign")  # one per band of the edges above


def start_distance_m(result: Result, optimal_viewpoints: dict[str, dict[str, float]]) -> float:
    """How far the start (the base's position) is from the optimal viewpoint of the pair's POI."""
    s, o = result["start_pose"], optimal_viewpoints[result["poi"]]
    return math.hypot(o["x"] - s["x"], o["y"] - s["y"])


def by_band(results: Sequence[Result], value, edges: Sequence[float]) -> list[dict[str, Any]]:
    """Pairs split at `edges` by `value(result)` (a band holds low <= value < high), each band's pair count and
    pooled accuracies."""
    bounds = [-math.inf, *edges, math.inf]
    bands = []
    for low, high in zip(bounds[:-1], bounds[1:]):
        mine = [r for r in results if low <= value(r) < high]
        bands.append({"low": None if low == -math.inf else low, "high": None if high == math.inf else high,
                      "pair_count": len(mine), **{name: percent([flag(r) for r in mine])
                                                 for name, flag in METRICS.items()}})
    return bands


def by_start(results: Sequence[Result], optimal_viewpoints: dict[str, dict[str, float]]
             ) -> dict[str, list[dict[str, Any]]]:
    return {"distance_m": by_band(results, lambda r: start_distance_m(r, optimal_viewpoints), START_DISTANCE_EDGES_M),
            "visible_fraction": by_band(results, lambda r: r["start_visible_fraction"], START_VISIBILITY_EDGES)}


def _mean(values: Iterable[float | None]) -> float | None:
    kept = [float(v) for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


# --- Markdown ---------------------------------------------------------------------------------------------------

def percent_text(v: float | None) -> str:
    return "–" if v is None else f"{v:.1f}"


def _num(v: float | None, digits: int = 2) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _poi_table(title: str, metric: str, rows: list[tuple[str, dict[str, Any]]], pois: Sequence[str],
               reference: tuple[str, Sequence[float]] | None) -> list[str]:
    lines = [f"### {title}", "", _row(["", *pois, "mean", "pooled", "pairs"]),
             _row(["---"] * (len(pois) + 4))]
    if reference is not None and tuple(pois) == PAPER_POIS:
        label, numbers = reference
        lines.append(_row([label, *(f"{v:.1f}" for v in numbers), "", "1679"]))
    for label, s in rows:
        lines.append(_row([label, *(percent_text(s["per_poi"][p][metric]) for p in pois), percent_text(s[metric]),
                           percent_text(s[metric + "_pooled"]), str(s["pair_count"])]))
    return lines + [""]


def markdown(report: dict[str, Any]) -> str:
    """The report as Markdown: the run, Table 1-style and Table 2-style tables with the paper's numbers, errors,
    speed and the commonest failures."""
    pois = report["pois"]
    variants = report["variants"]
    main = [(k, v) for k, v in variants.items() if v["variant"]["ablation"] is None]
    ablations = [(k, v) for k, v in variants.items() if v["variant"]["ablation"] is not None]
    sp = report["speed"]
    lines = ["# Viewpoint benchmark on the simulated street", "",
             f"`{report['command']}`", "",
             f"{report['pairs']} start/POI pairs" + (f" (a seeded sample of the {report['test_set_pairs']} pairs "
                                                       "of the full test set)" if report["limited"] and
                                                     report["test_set_pairs"] else
                                                     " (a seeded sample)" if report["limited"] else
                                                     " (the full test set)")
             + f", seed {report['seed']}, {report['workers']} worker(s), {len(variants)} variant(s), "
               f"wall time {sp['wall_time_s']:.0f} s.", "",
             "Test set: every start node x heading x POI where the POI is at least partly visible at the start "
             "and the text detector finds a box on it. Distance accuracy: the final camera within "
             f"{PAPER_CRITERION.position_m:g} m and {PAPER_CRITERION.heading_deg:g}° of the optimal viewpoint "
             f"(paper) or {STRICT_CRITERION.position_m:g} m and {STRICT_CRITERION.heading_deg:g}° (strict), "
             "tolerances inclusive. Template accuracy: the POI matched with score >= 0.5 at the final pose. "
             "mean = mean of the per-POI accuracies (the paper's mean ACC); pooled = share of all pairs.", "",
             "## Variants", "", _row(["variant", "method", "depth", "normals", "closed-loop refine", "ablation"]),
             _row(["---"] * 6)]
    for key, v in variants.items():
        d = v["variant"]
        lines.append(_row([key, d["method"], d["depth"], d["normal_source"], "yes" if d["refine"] else "no",
                           d["ablation"] or ""]))
    lines += ["", "## Table 1: accuracy per POI (%)", ""]
    lines += _poi_table(f"Distance accuracy, paper criterion ({PAPER_CRITERION.position_m:g} m, "
                        f"{PAPER_CRITERION.heading_deg:g}°)", "distance_accuracy_paper", main, pois,
                        ("paper (reported)", PAPER_DISTANCE))
    lines += _poi_table(f"Distance accuracy, strict criterion ({STRICT_CRITERION.position_m:g} m, "
                        f"{STRICT_CRITERION.heading_deg:g}°)", "distance_accuracy_strict", main, pois, None)
    lines += _poi_table("Template-matching accuracy", "template_accuracy", main, pois,
                        ("paper (reported)", PAPER_TEMPLATE))
    if ablations:
        base = ablations[0][1]["variant"]
        lines += ["## Table 2: ablations, distance accuracy, paper criterion (%)", "",
                  f"Run with the configuration of `{base['method']}/{base['depth']}` (method {base['method']}, "
                  f"depth {base['depth']}, normals {base['normal_source']}, closed-loop refine "
                  f"{'on' if base['refine'] else 'off'}); the full row is that variant.", "",
                  _row(["", *pois, "mean", "pooled", "pairs"]), _row(["---"] * (len(pois) + 4))]
        full_key = f"{base['method']}/{base['depth']}"
        for name, numbers in PAPER_ABLATIONS.items():
            if tuple(pois) == PAPER_POIS:
                lines.append(_row([f"paper (reported): {name}", *(f"{v:.1f}" for v in numbers), "", "1679"]))
        if tuple(pois) == PAPER_POIS:
            lines.append(_row(["paper (reported): full", *(f"{v:.1f}" for v in PAPER_DISTANCE), "", "1679"]))
        rows = ablations + ([(full_key + " (full)", variants[full_key])] if full_key in variants else [])
        for label, s in rows:
            lines.append(_row([label, *(percent_text(s["per_poi"][p]["distance_accuracy_paper"]) for p in pois),
                               percent_text(s["distance_accuracy_paper"]), percent_text(s["distance_accuracy_paper_pooled"]),
                               str(s["pair_count"])]))
        lines.append("")
    lines += ["## Errors and outcomes", "",
              "Drove into an obstacle: the true path touched a facade or an occluder standing on the ground (the "
              "robot as a disc of half its wheel separation). The mock base has no collisions, so such a pair "
              "still ends where the drive took it; on a robot it would have hit something.", "",
              _row(["variant", "median position error (m)", "median heading error (°)",
                    "median relocalisation error (m)", "outcomes", "drove into an obstacle (of them reached)",
                    "measuring legs driven"]),
              _row(["---"] * 7)]
    for key, s in variants.items():
        outcomes = ", ".join(f"{k} {n}" for k, n in sorted(s["outcomes"].items()))
        hits = s.get("collisions")
        lines.append(_row([key, _num(s["median_position_error_m"]), _num(s["median_heading_error_deg"], 1),
                           _num(s["median_relocalisation_error_m"]), outcomes,
                           f"{hits['pairs']} ({hits['reached_paper']})" if hits else "not checked",
                           str(s.get("measuring_legs", 0))]))
    lines += ["", "## Outcome against truth", "",
              f"What the agent said (DONE or FAILED) against where it ended, by the strict criterion "
              f"({STRICT_CRITERION.position_m:g} m, {STRICT_CRITERION.heading_deg:g}°). DONE precision: DONE "
              "pairs that are there; FAILED but there: a share of all pairs.", "",
              _row(["variant", "DONE, there", "DONE, not there", "FAILED, there", "FAILED, not there",
                    "DONE precision (%)", "FAILED but there (%)"]),
              _row(["---"] * 7)]
    for key, s in variants.items():
        t = s["outcome_truth"]
        lines.append(_row([key, str(t["done_there"]), str(t["done_not_there"]), str(t["failed_there"]),
                           str(t["failed_not_there"]), percent_text(t["done_precision"]),
                           percent_text(t["failed_there_share"])]))
    estimate = (f" At this run's CPU time per pair ({sp['cpu_s_per_pair']:.1f} s for all variants), the full test "
                f"set of {report['test_set_pairs']} pairs would take about {sp['estimated_full_run_s'] / 60:.0f} min "
                f"with {report['workers']} worker(s) on free cores." if sp.get("estimated_full_run_s") else "")
    lines += ["", "## Speed", "",
              f"{sp['episodes']} episodes in {sp['episodes_wall_s']:.0f} s with {report['workers']} worker(s): "
              f"{_num(sp['episodes_per_s'])} episodes/s. Test set: {sp['views_evaluated']} views evaluated in "
              f"{sp['test_set_s']:.0f} s ({sp['views_from_cache']} more from the cache). Total wall time "
              f"{sp['wall_time_s']:.0f} s.{estimate} Perception steps that reused a reading of the same frame by "
              "another variant of the pair are not in the latency columns. The executor's loop rate is on the "
              "simulated clock.", "",
              _row(["variant", "perception step median (ms)", "p95 (ms)", "observations timed",
                    "executor loop rate median (Hz)", "episode wall median (s)", "episode CPU mean (s)"]),
              _row(["---"] * 7)]
    for key, s in variants.items():
        v = s["speed"]
        lines.append(_row([key, _num(v["perception_step_ms_median"], 0), _num(v["perception_step_ms_p95"], 0),
                           str(v["observations"]), _num(v["loop_rate_hz_median"], 1),
                           _num(v["episode_wall_s_median"]), _num(v["episode_cpu_s_mean"])]))
    with_bands = [(k, s) for k, s in variants.items() if s.get("by_start")]
    if with_bands:
        lines += ["", "## Where the misses are", "",
                  "Distance accuracy, paper criterion (%), by the start's distance to the optimal viewpoint and by "
                  "the share of the sign in view at the start."]
        first = with_bands[0][1]["by_start"]
        for name, labels in (("distance_m", [_metres_label(b) for b in first["distance_m"]]),
                             ("visible_fraction", START_VISIBILITY_LABELS)):
            bands = first[name]
            lines += ["", _row(["", *labels]), _row(["---"] * (len(bands) + 1)),
                      _row(["pairs", *(str(b["pair_count"]) for b in bands)])]
            lines += [_row([k, *(percent_text(b["distance_accuracy_paper"]) for b in s["by_start"][name])])
                      for k, s in with_bands]
    lines += ["", "## Why pairs missed the paper criterion", ""]
    for key, s in variants.items():
        if s["failure_reasons"]:
            lines.append(f"- **{key}**: " + "; ".join(f"{f['reason']} ({f['pairs']})" for f in s["failure_reasons"]))
    return "\n".join(lines) + "\n"


def _metres_label(band: dict[str, Any]) -> str:
    low, high = band["low"], band["high"]
    if low is None:
        return f"< {high:g} m"
    return f">= {low:g} m" if high is None else f"{low:g}–{high:g} m"


# --- plot -------------------------------------------------------------------------------------------------------

PALETTE = [(200, 120, 40), (40, 160, 40), (40, 40, 210), (160, 60, 160), (20, 170, 200), (120, 120, 0),
           (90, 90, 200)]
REFERENCE_COLOUR = (150, 150, 150)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def plot(report: dict[str, Any], world, path: Path) -> None:
    """Per-POI distance accuracy (paper criterion) as bars per variant beside the paper's, over a top-down map of
    the final camera positions (dots, one colour per variant) and the optimal viewpoints (green arrows)."""
    from mocks.map_view import MapView

    view = MapView(world, px_per_m=18.0)
    grid = view.draw()
    variants = [(k, v) for k, v in report["variants"].items()]
    for i, (_, v) in enumerate(variants):
        colour = PALETTE[i % len(PALETTE)]
        for r in v["pairs"]:
            cam = r.get("final_camera_pose")
            if cam:
                cv2.circle(grid, view.to_px(cam["x"], cam["y"]), 2, colour, -1, cv2.LINE_AA)
    for poi, ov in report["optimal_viewpoints"].items():
        view.draw_pose(grid, ov["x"], ov["y"], math.radians(ov["yaw_deg"]), (0, 160, 0))
    cv2.putText(grid, "final camera positions (dots, colour of the variant above); optimal viewpoints (green arrows)",
                (10, 18), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    bars = _bars(report, variants, grid.shape[1])
    cv2.imwrite(str(path), np.vstack([bars, grid]))


def _bars(report: dict[str, Any], variants: list[tuple[str, dict[str, Any]]], width: int) -> np.ndarray:
    pois = list(report["pois"])
    series: list[tuple[str, tuple[int, int, int], list[float | None]]] = []
    if tuple(pois) == PAPER_POIS:
        series.append(("paper (reported)", REFERENCE_COLOUR, list(PAPER_DISTANCE[:-1])))
    for i, (key, v) in enumerate(variants):
        series.append((key, PALETTE[i % len(PALETTE)],
                       [v["per_poi"][p]["distance_accuracy_paper"] for p in pois]))
    height, top, bottom, left = 360, 50, 50, 50
    img = np.full((height, width, 3), 255, np.uint8)
    cv2.putText(img, "distance accuracy per POI, paper criterion (5 m, 60 deg), %", (left, 22), FONT, 0.55,
                (0, 0, 0), 1, cv2.LINE_AA)
    plot_h = height - top - bottom
    for pct in (0, 50, 100):
        y = top + int(round(plot_h * (1 - pct / 100)))
        cv2.line(img, (left, y), (width - 10, y), (220, 220, 220), 1)
        cv2.putText(img, str(pct), (10, y + 4), FONT, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    group_w = (width - left - 10) / max(1, len(pois))
    bar_w = max(2, int(group_w * 0.8 / max(1, len(series))))
    for j, poi in enumerate(pois):
        x0 = left + int(j * group_w + group_w * 0.1)
        for i, (_, colour, values) in enumerate(series):
            v = values[j]
            if v is not None:
                y = top + int(round(plot_h * (1 - v / 100)))
                cv2.rectangle(img, (x0 + i * bar_w, y), (x0 + (i + 1) * bar_w - 2, top + plot_h), colour, -1)
        cv2.putText(img, poi, (x0, top + plot_h + 18), FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    x = left
    for label, colour, _ in series:  # legend
        cv2.rectangle(img, (x, height - 20), (x + 14, height - 8), colour, -1)
        cv2.putText(img, label, (x + 18, height - 9), FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        x += 30 + cv2.getTextSize(label, FONT, 0.42, 1)[0][0]
    return img
