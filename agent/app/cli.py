"""The `gope` command. Each subcommand imports what it needs lazily so `gope --help` stays instant.

Exit status: 0 success, 1 the job ran but failed (e.g. the robot did not reach the viewpoint), 2 bad input or
an unusable device/model (one clear message, no traceback), 128 + the signal's number when interrupted: 130 Ctrl-C,
143 SIGTERM, 129 SIGHUP (the motors are commanded to zero first).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import signal
import sys
from pathlib import Path
from typing import Callable, Sequence

from agent import __version__

EXIT_FAILED = 1
EXIT_USAGE = 2


class UsageError(Exception):
    """Bad command-line input: the message says which option and what was expected."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (the usage block is one `--help` away)."""

    def error(self, message: str):
        command = self.prog.removeprefix("gope").strip()
        self.exit(EXIT_USAGE, f"gope: error: {command + ': ' if command else ''}{message} (see `{self.prog} --help`)\n")


# Options whose value may start with '-' (a negative coordinate): argparse would read it as an option.
_SIGNED_VALUE_OPTIONS = ("--start", "--pose", "--mount", "--normal", "--map-pose")
_SIGNED_VALUE = re.compile(r"^-[\d.]")


def _join_signed_values(argv: Sequence[str]) -> list[str]:
    """`--start -1,2,3` as `--start=-1,2,3`."""
    out: list[str] = []
    for arg in argv:
        if out and out[-1] in _SIGNED_VALUE_OPTIONS and _SIGNED_VALUE.match(arg):
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def _usable_folder(path: Path, option: str) -> None:
    """Create an output folder now, so a file or an unwritable place in its way is one clear line, not a
    traceback at the end of a long run."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise UsageError(f"{option} {path}: exists and is not a folder") from None
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot be used as a folder ({exc.strerror or exc})") from None


def _floats(text: str, n: int, option: str) -> tuple[float, ...]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise UsageError(f"{option} {text!r}: expected {n} comma-separated numbers") from None
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise UsageError(f"{option} {text!r}: expected {n} comma-separated finite numbers")
    return values


def _ask(prompt: str) -> str:
    """Ask on stderr, so a --json stdout stays one parsable object. EOF (no terminal) raises EOFError."""
    sys.stderr.write(prompt)
    sys.stderr.flush()
    line = sys.stdin.readline()
    if not line:
        raise EOFError
    return line


def _print_json(obj: object) -> None:
    import json  # only the --json paths pay for it

    json.dump(obj, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")


# --- gope config check -------------------------------------------------------------------------------------------

def cmd_config_check(args: argparse.Namespace) -> int:
    from agent.app.robot_config import check_robot_config

    warnings: list[str] = []  # a POI only its templates can match, ...: the file is usable, so status 0
    cfg = check_robot_config(args.file, warnings.append if args.json else
                             lambda line: print(f"gope: warning: {line}", file=sys.stderr))
    if args.json:
        _print_json({"file": str(args.file), "ok": True, "name": cfg.name, "camera": cfg.camera.driver,
                     "base": cfg.base.driver, "depth": cfg.depth.source, "method": cfg.planner.method,
                     "warnings": warnings})
    else:
        print(f"{args.file}: ok — robot '{cfg.name}', camera {cfg.camera.driver}, base {cfg.base.driver}, "
              f"depth {cfg.depth.source}, planner {cfg.planner.method}")
    return 0


def cmd_config_schema(args: argparse.Namespace) -> int:
    from agent.app.robot_config import robot_config_schema

    _print_json(robot_config_schema())
    return 0


# --- gope replay -------------------------------------------------------------------------------------------------

def cmd_replay(args: argparse.Namespace) -> int:
    from agent.app.record_run import RECORDING_NAME
    from agent.app.replay import replay
    from agent.app.replay_folder import run_folders

    if args.run_dir.is_dir() and not (args.run_dir / RECORDING_NAME).exists() and run_folders(args.run_dir):
        return _replay_folder(args)
    result = replay(args.run_dir, config_path=args.config, world_path=args.world,
                    progress=None if args.json else print)
    if args.json:
        _print_json(result)
    else:
        changed = ", ".join(f"{k} {n}" for k, n in result["changed"].items() if n) or "nothing"
        print(f"{result['replayed']} of {result['observations']} observations replayed on {result['frames']} "
              f"recorded frames: {result['identical']} identical; changed: {changed}; "
              f"{result['plans_identical']} of {result['plans']} planned commands identical")
    return 0


def _replay_folder(args: argparse.Namespace) -> int:
    from agent.app.eval.bench_report import percent_text
    from agent.app.replay_folder import replay_folder

    result = replay_folder(args.run_dir, config_path=args.config, world_path=args.world,
                           progress=lambda line: print(line, file=sys.stderr))
    if args.json:
        _print_json(result)
        return 0
    rec, rep = result["recorded"], result["replayed"]
    print(f"{result['runs']} runs ({result['runs_with_truth']} with the simulator's truth): "
          f"{result['looks_identical']} of {result['looks']} looks and {result['plans_identical']} of "
          f"{result['plans']} plans the same as recorded")
    print(f"{'POI':20s} {'runs':>4s}  {'paper %':>15s}  {'strict %':>15s}  {'template %':>15s}   recorded -> replayed")
    for poi in result["pois"]:
        a, b = rec["per_poi"][poi], rep["per_poi"][poi]
        cells = [f"{percent_text(a[k])} -> {percent_text(b[k])}" for k in ("distance_accuracy_paper", "distance_accuracy_strict",
                                                            "template_accuracy")]
        print(f"{poi:20s} {a['pair_count']:4d}  " + "  ".join(f"{c:>15s}" for c in cells))
    for skipped in result["skipped"]:
        print(f"skipped {skipped['run_dir']}: {skipped['why']}")
    return 0


# --- gope plan ---------------------------------------------------------------------------------------------------

def cmd_plan(args: argparse.Namespace) -> int:
    from agent.geometry import CameraMount, PoiObservation, plan_path

    normal = _floats(args.normal, 2, "--normal")
    mount = CameraMount()
    if args.mount:
        x, y, yaw_deg = _floats(args.mount, 3, "--mount")
        mount = CameraMount(x=x, y=y, yaw=math.radians(yaw_deg))
    try:
        obs = PoiObservation(bearing=math.radians(args.bearing_deg), z_depth=args.z_depth, normal=normal,
                             height_ratio=args.height_ratio, center_z_depth=args.center_z_depth)
        cmd = plan_path(obs, args.optimal_ratio, mount=mount, method=args.method, center=not args.no_centre)
    except ValueError as exc:
        raise UsageError(f"cannot plan: {exc}") from None
    if args.json:
        _print_json(cmd.as_dict())
    else:
        print(cmd.describe())
    return 0


# --- gope models -------------------------------------------------------------------------------------------------

def cmd_models(args: argparse.Namespace) -> int:
    from agent.perception import models
    from agent.perception.scripts import ctc_dictionary, describe_scripts

    if args.action == "fetch":  # a no-op when both are present and verified
        models.ensure_models(args.model_dir)
    statuses = models.model_status(args.model_dir)
    ok = all(s.present and s.sha_ok for s in statuses)
    # the recogniser's dictionary says which scripts it can ever read
    entries = [{**s.as_dict(), **(_reads(ctc_dictionary, s.path) if s.name == "rec" and s.present else {})}
               for s in statuses]
    tesseract = _tesseract_reads()
    if args.json:
        _print_json({"ok": ok, "models": entries, "tesseract": tesseract})
    else:
        def reads(entry: dict) -> str:
            return describe_scripts(entry["scripts"]) if entry["scripts"] is not None else f"nothing: {entry['why']}"

        for s, entry in zip(statuses, entries):
            state = "ok" if s.present and s.sha_ok else ("corrupt (sha256 mismatch)" if s.present else "missing")
            print(f"{s.name:32s} {state:28s} {s.path}")
            if "scripts" in entry:
                print(f"  reads {reads(entry)}")
        if tesseract["binary"] is None:
            print(f"{'tesseract (fallback reader)':32s} {'not installed':28s} {tesseract['install']}")
        else:
            print(f"{'tesseract (fallback reader)':32s} {'ok':28s} {tesseract['binary']} ({tesseract['tessdata']})")
            for language in tesseract["languages"]:
                print(f"  {language['name']} reads {reads(language)}")
        if not ok:
            print("some models are missing or corrupt: run `gope models fetch`", file=sys.stderr)
    return 0 if ok else EXIT_USAGE


def _reads(dictionary: Callable[[Path], list[str]], path: Path) -> dict:
    """{"scripts": characters per script} of a recogniser's dictionary file, or {"scripts": None, "why": ...}."""
    from agent.perception.scripts import scripts_of

    try:
        return {"scripts": scripts_of(dictionary(path))}
    except (OSError, ValueError) as exc:
        return {"scripts": None, "why": str(exc)}


def _tesseract_reads() -> dict:
    """The optional fallback reader: the `tesseract` on PATH and what each of its languages reads."""
    from agent.perception.tesseract_reader import find_tesseract, install_hint, language_dictionary

    setup = find_tesseract()
    if setup is None:
        return {"binary": None, "install": install_hint(["kor"])}
    return {"binary": setup.binary, "tessdata": str(setup.tessdata),
            "languages": [{"name": name, "path": str(setup.traineddata(name)),
                           **_reads(language_dictionary, setup.traineddata(name))} for name in setup.languages]}


# --- gope sim render ---------------------------------------------------------------------------------------------

def cmd_sim_render(args: argparse.Namespace) -> int:
    from agent.app.assembly import camera_intrinsics
    from agent.app.robot_config import load_robot_config
    from mocks.sim_render import write_render_outputs
    from mocks.world import load_world

    cfg = load_robot_config(args.config)
    world = load_world(args.world)
    x, y, yaw_deg = _floats(args.pose, 3, "--pose")
    paths = write_render_outputs(world, (x, y, math.radians(yaw_deg)), Path(args.out), camera_intrinsics(cfg),
                                 cfg.camera.mount, args.seed)
    if args.json:
        _print_json({"files": [str(p) for p in paths]})
    else:
        for p in paths:
            print(p)
    return 0


# --- gope dry-run / run ------------------------------------------------------------------------------------------

def cmd_dry_run(args: argparse.Namespace) -> int:
    from agent.app.dry_run import dry_run

    start = _floats(args.start, 3, "--start") if args.start else None
    result = dry_run(config_path=args.config, world_path=args.world, poi=args.poi, start=start,
                     depth=args.depth, method=args.method, seed=args.seed, out_dir=args.out,
                     echo=None if args.json else print, base=args.base, fault=args.fault,
                     record=not args.no_record, board_heights=not args.no_board_heights)
    if args.json:
        _print_json(result.as_dict())
    return _outcome_status("dry-run", result.as_dict(), ("done",))


def cmd_run(args: argparse.Namespace) -> int:
    from agent.app.real_run import real_run

    result = real_run(config_path=args.config, poi=args.poi, assume_yes=args.yes, dry_plan=args.dry_plan,
                      out_dir=args.out, echo=None if args.json else print, ask=_ask, record=not args.no_record)
    if args.json:
        _print_json(result)
    return _outcome_status("run", result, ("done", "planned"))


def _outcome_status(command: str, result: dict, good: tuple[str, ...]) -> int:
    """0 for a good outcome; else the reason as one line on stderr (with --json too) and status 1."""
    if result["outcome"] in good:
        return 0
    print(f"gope: {command} failed: {result['reason']}", file=sys.stderr)
    return EXIT_FAILED


# --- gope hw -----------------------------------------------------------------------------------------------------

def cmd_hw(args: argparse.Namespace) -> int:
    from agent.app import hardware

    if args.action == "probe":
        report = hardware.probe(args.config)
        if args.json:
            _print_json(report)
        else:
            print(hardware.format_probe(report))
        return 0 if hardware.base_usable(report) else EXIT_USAGE
    report = hardware.jog(args.config, assume_yes=args.yes, ask=_ask, echo=None if args.json else print)
    if args.json:
        _print_json(report)
    return 0 if report.get("ok") else EXIT_FAILED


# --- gope poi ----------------------------------------------------------------------------------------------------

def cmd_poi(args: argparse.Namespace) -> int:
    if args.action == "add":
        from agent.app.poi_edit import add_poi

        poi = _poi_from_args(args)
        index = add_poi(args.config, poi)
        if args.json:
            _print_json({"config": str(args.config), "index": index, "poi": dataclasses.asdict(poi)})
        else:
            print(f"{args.config}: added POI {poi.name!r} as pois[{index}] (text {poi.text!r}, "
                  f"{len(poi.templates)} template(s))")
        return 0
    from agent.app.poi_capture import capture

    if args.frames < 1:
        raise UsageError(f"--frames {args.frames}: expected at least 1")
    report = capture(args.config, args.name, frames=args.frames, out_dir=args.out,
                     ask=None if args.yes or not sys.stdin.isatty() else _ask, echo=None if args.json else print)
    if args.json:
        _print_json(report)
    return _outcome_status("poi capture", report, ("captured",))


# The command-line option of each key of a POI, to name in a message.
_POI_OPTIONS = {"name": "--name", "text": "--text", "templates": "--template", "sign_height_m": "--sign-height-m",
                "map_pose": "--map-pose"}


def _poi_from_args(args: argparse.Namespace):
    """The POI the options describe, validated as the config's loader would; a mistake names its option."""
    from agent.app.poi_edit import template_reference
    from agent.config import PoiConfig
    from agent.kernel.config_error import ConfigError
    from agent.kernel.validation import build

    if not args.text.strip():
        raise UsageError(f"--text {args.text!r}: the sign's text is blank")
    data: dict = {"name": args.name, "text": args.text,
                  "templates": [template_reference(args.config, Path(t)) for t in args.template]}
    if args.sign_height_m is not None:
        data["sign_height_m"] = args.sign_height_m
    if args.map_pose:
        x, y, yaw_deg = _floats(args.map_pose, 3, "--map-pose")
        data["map_pose"] = {"x_m": x, "y_m": y, "yaw_deg": yaw_deg}
    try:
        return build(PoiConfig, data, "")
    except ConfigError as exc:
        raise ConfigError.of([ConfigError(_POI_OPTIONS.get(re.split(r"[.\[]", p.key)[0], "gope poi add"),
                                          p.key if "." in p.key else "", p.value, p.expected)
                              for p in exc.problems]) from None


# --- gope bench --------------------------------------------------------------------------------------------------

def cmd_bench_viewpoint(args: argparse.Namespace) -> int:
    from agent.app.eval.bench import run_viewpoint_bench

    report = run_viewpoint_bench(world_path=args.world, config_path=args.config, method=args.method,
                                 depth=args.depth, ablation=args.ablation, limit=args.limit,
                                 workers=args.workers, seed=args.seed, out_dir=args.out,
                                 progress=not args.json, board_heights=not args.no_board_heights)
    if args.json:
        _print_json(report)
    else:
        for key, v in report["variants"].items():
            print(f"{key:24s} paper criterion {v['distance_accuracy_paper']:5.1f} %, strict (1 m, 15°) "
                  f"{v['distance_accuracy_strict']:5.1f} %, template {v['template_accuracy']:5.1f} %")
        print(f"report: {Path(args.out) / 'report.md'}")
    return 0


# --- parser ------------------------------------------------------------------------------------------------------

def _json_option(parser: argparse.ArgumentParser, help: str = "machine-readable output") -> None:
    parser.add_argument("--json", action="store_true", help=help)


def _world_option(parser: argparse.ArgumentParser, default: Path) -> None:
    from agent.kernel.config_error import display_path

    parser.add_argument("--world", type=Path, default=default, metavar="FILE",
                        help=f"simulated street, a world YAML file (default: {display_path(default)})")


def _robot_config_option(parser: argparse.ArgumentParser, default: Path | None = None) -> None:
    """--config, required when there is no default (the real-hardware commands never guess a robot)."""
    from agent.kernel.config_error import display_path

    shown = f" (default: {display_path(default)})" if default is not None else ""
    parser.add_argument("--config", type=Path, default=default, required=default is None, metavar="FILE",
                        help=f"robot config YAML: camera, mount, base, limits, depth source{shown}")


def _seed_option(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("--seed", type=int, default=0, help=f"seed of {what} (default 0)")


def _out_option(parser: argparse.ArgumentParser, default: Path, what: str) -> None:
    parser.add_argument("--out", type=Path, default=default, metavar="DIR", help=f"{what} (default {default})")


def _config_arguments(c: argparse.ArgumentParser) -> None:
    csub = c.add_subparsers(dest="action", metavar="ACTION", required=True)
    cc = csub.add_parser("check", help="validate one robot config file, the model files it uses and whether its "
                                       "recognisers read each POI's text")
    cc.add_argument("file", type=Path, help="robot config YAML to check")
    _json_option(cc)
    cc.set_defaults(func=cmd_config_check)
    cs = csub.add_parser("schema", help="print the JSON Schema of robot config files (for editors)",
                         description="The JSON Schema (draft 2020-12) of a robot config file on stdout: point your "
                                     "editor's YAML language server at it for completion and checks as you type.")
    cs.set_defaults(func=cmd_config_schema)


def _plan_arguments(pl: argparse.ArgumentParser) -> None:
    from agent.plan_method import METHODS

    pl.description = "An observation in, the guidance command out (geometry only, no hardware)."
    pl.add_argument("--bearing-deg", type=float, required=True,
                    help="POI bearing in the camera frame, degrees CCW (right of centre is negative)")
    pl.add_argument("--z-depth", type=float, required=True, help="POI z-depth, metres")
    pl.add_argument("--normal", required=True, metavar="NX,NY",
                    help="facade normal in the camera frame (x forward, y left), e.g. --normal=-0.8,0.6")
    pl.add_argument("--height-ratio", type=float, required=True, help="POI image height / image height")
    pl.add_argument("--center-z-depth", type=float, default=None,
                    help="z-depth at the image centre, metres (needed by --method paper)")
    pl.add_argument("--optimal-ratio", type=float, default=0.10, help="optimal height ratio (default 0.10)")
    pl.add_argument("--mount", metavar="X,Y,YAW_DEG", help="camera pose on the base (metres, degrees)")
    pl.add_argument("--method", choices=METHODS, default="exact",
                    help="exact SE(2) geometry or the paper's equations (default exact)")
    pl.add_argument("--no-centre", action="store_true", help="plan without the centring turn")
    _json_option(pl)
    pl.set_defaults(func=cmd_plan)



def _models_arguments(m: argparse.ArgumentParser) -> None:
    m.add_argument("action", nargs="?", choices=("list", "fetch"), default="list",
                   help="list (and verify) the cached models and what the text recognisers read (the OCR model, "
                        "the optional Tesseract's languages), or fetch the missing models (default list)")
    m.add_argument("--model-dir", type=Path, default=None, help="model cache (default $GOPE_MODEL_DIR or "
                                                               "~/.cache/gope/models)")
    _json_option(m)
    m.set_defaults(func=cmd_models)



def _sim_arguments(s: argparse.ArgumentParser) -> None:
    from configs import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD

    ssub = s.add_subparsers(dest="action", metavar="ACTION", required=True)
    sr = ssub.add_parser("render", help="render one view: colour, depth, normals and a top-down map PNG")
    _world_option(sr, DEFAULT_WORLD)
    _robot_config_option(sr, DEFAULT_ROBOT_CONFIG)
    sr.add_argument("--pose", required=True, metavar="X,Y,YAW_DEG", help="base pose in the world")
    _out_option(sr, Path("runs/render"), "folder for the PNGs")
    _seed_option(sr, "textures, exposure and sensor noise")
    _json_option(sr)
    sr.set_defaults(func=cmd_sim_render)



def _dry_run_arguments(d: argparse.ArgumentParser) -> None:
    from agent.depth_source import DEPTH_SOURCES
    from agent.plan_method import METHODS
    from configs import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD

    d.description = ("Runs LOST→SEARCH→CENTRALIZE→PLAN→EXECUTE→VERIFY on the mock base and camera, faster than real "
                     "time, and writes a run folder with images, map and log.")
    _robot_config_option(d, DEFAULT_ROBOT_CONFIG)
    _world_option(d, DEFAULT_WORLD)
    d.add_argument("--poi", default=None,
                   help="target POI name (default: the nearest POI on the map); without --start the run starts "
                        "from a seeded pose of the start grid where this POI is in view")
    d.add_argument("--start", default=None, metavar="X,Y,YAW_DEG",
                   help="true start pose of the robot (default: a seeded pose of the world's start grid)")
    d.add_argument("--depth", choices=DEPTH_SOURCES, default=None,
                   help="override the config's depth source")
    d.add_argument("--method", choices=METHODS, default=None, help="override the planning method")
    d.add_argument("--base", choices=("sim", "dynamixel", "create2"), default=None,
                   help="the base to dry-run on (default: the config's). sim: the mock base, faster than real time; "
                        "dynamixel / create2: hardware in the loop, the real driver and executor on a byte-level "
                        "emulator in real time (a config without that base borrows the shipped TurtleBot3 / "
                        "Create 2 base section)")
    d.add_argument("--no-record", action="store_true",
                   help="do not write run.mcap (every frame, odometry, command and event of the run, for Foxglove, "
                        "ros2 bag play and `gope replay`)")
    d.add_argument("--no-board-heights", action="store_true",
                   help="do not tell the robot the sign boards' heights (a camera-only robot whose signs were never "
                        "measured): `--depth geometric` then scales by the ground line and a measuring leg")
    d.add_argument("--fault", default=None, metavar="KIND",
                   help="with --base dynamixel|create2: inject a fault once the robot drives forward and report "
                        "how fast the wheels stood still. Device: drop-replies, bad-crc, vanish, stall, "
                        "hardware-error (dynamixel), mode-change, bump, wheel-drop (create2); host: sigint, sigterm, "
                        "pause (the main thread stalls 150 ms)")
    _seed_option(d, "every random draw of the episode (rendering, depth error, odometry) and, without --start, "
                    "the start pose")
    _out_option(d, Path("runs"), "parent folder of the run folder")
    _json_option(d, "one JSON object on stdout")
    d.set_defaults(func=cmd_dry_run)



def _replay_arguments(rp: argparse.ArgumentParser) -> None:
    from configs import DEFAULT_WORLD

    rp.description = ("Perception on the frames of RUN_DIR/run.mcap, frame by frame beside what the run measured "
                      "(match, score, bearing, z-depth, normal, height ratio), every planned command re-planned from "
                      "the replayed look, and what changed. With the run's own config the numbers are the same; give "
                      "--config to see what a changed setting would have done, without driving again.")
    rp.add_argument("run_dir", type=Path, metavar="RUN_DIR",
                    help="a run folder holding run.mcap, or a folder of run folders: then the per-POI figures "
                         "(paper / strict distance accuracy, template accuracy) recorded and replayed, as the "
                         "benchmark reports them")
    rp.add_argument("--config", type=Path, default=None, help="robot config to replay with (default: the run's)")
    _world_option(rp, DEFAULT_WORLD)
    _json_option(rp)
    rp.set_defaults(func=cmd_replay)



def _run_arguments(r: argparse.ArgumentParser) -> None:
    r.description = ("Runs the agent on the drivers named in the config. The robot moves only after you confirm "
                     "(or pass --yes).")
    _robot_config_option(r)
    r.add_argument("--poi", required=True, help="target POI name from the config")
    r.add_argument("--yes", action="store_true", help="do not ask before moving")
    r.add_argument("--dry-plan", action="store_true", help="observe and print the command, never move")
    _out_option(r, Path("runs"), "parent folder of the run folder")
    _json_option(r, "one JSON object on stdout")
    r.add_argument("--no-record", action="store_true", help="do not write run.mcap (frames, odometry, commands, "
                                                          "events; for Foxglove and ros2 bag play)")
    r.set_defaults(func=cmd_run)



def _hw_arguments(h: argparse.ArgumentParser) -> None:
    hsub = h.add_subparsers(dest="action", metavar="ACTION", required=True)
    hp = hsub.add_parser("probe", help="report attached serial ports, servos and OAK devices (never moves)")
    _robot_config_option(hp)
    _json_option(hp)
    hp.set_defaults(func=cmd_hw)
    hj = hsub.add_parser("jog", help="turn 10° and drive 0.1 m, after confirmation, and report odometry")
    _robot_config_option(hj)
    hj.add_argument("--yes", action="store_true", help="do not ask before moving")
    _json_option(hj)
    hj.set_defaults(func=cmd_hw)



def _poi_arguments(po: argparse.ArgumentParser) -> None:
    posub = po.add_subparsers(dest="action", metavar="ACTION", required=True)
    pa = posub.add_parser("add", help="add one POI to a robot config's `pois:`",
                          description="Adds one POI to the config's `pois:`, keeping the file's comments and layout. "
                                      "The file is replaced (atomically) only when the result loads.")
    _robot_config_option(pa)
    pa.add_argument("--name", required=True, help="the POI's name, as `gope run --poi` takes it")
    pa.add_argument("--text", required=True, help="the text on its sign, as perception should read it")
    pa.add_argument("--sign-height-m", type=float, default=None, metavar="H",
                    help="the sign board's height, metres (gives the geometric depth source a scale)")
    pa.add_argument("--map-pose", default=None, metavar="X,Y,YAW_DEG",
                    help="the sign on the map: position (m) and the direction it faces (deg); a run that reaches it "
                         "reports where the robot is")
    pa.add_argument("--template", action="extend", nargs="+", default=[], metavar="IMG",
                    help="image(s) of the sign, cropped to its board (see `gope poi capture`)")
    _json_option(pa, "one JSON object on stdout")
    pa.set_defaults(func=cmd_poi)
    pc = posub.add_parser("capture", help="template images of a POI's sign from the robot's camera (never moves)",
                          description="Takes frames with the camera the config names, finds the POI's sign in each "
                                      "as a run would, saves it cropped to its board (and a preview of the frame) and "
                                      "adds the images to the POI's `templates:`. Between frames it waits for you to "
                                      "move the robot or the camera to another angle; it never drives the base.")
    _robot_config_option(pc)
    pc.add_argument("--name", required=True, help="the POI, by name (add it first with `gope poi add`)")
    pc.add_argument("--frames", type=int, default=3, metavar="N", help="frames to take (default 3)")
    pc.add_argument("--yes", action="store_true",
                    help="do not wait for Enter between frames: take them half a second apart")
    pc.add_argument("--out", type=Path, default=None, metavar="DIR",
                    help="folder for the images (default: templates/NAME beside the config)")
    _json_option(pc, "one JSON object on stdout")
    pc.set_defaults(func=cmd_poi)



def _bench_arguments(b: argparse.ArgumentParser) -> None:
    from agent.depth_source import DEPTH_SOURCES
    from agent.plan_method import METHODS
    from configs import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD

    bsub = b.add_subparsers(dest="action", metavar="ACTION", required=True)
    bv = bsub.add_parser("viewpoint", help="reproduce the paper's evaluation on the simulated street")
    _world_option(bv, DEFAULT_WORLD)
    _robot_config_option(bv, DEFAULT_ROBOT_CONFIG)
    bv.add_argument("--method", choices=(*METHODS, "both"), default="both",
                    help="planner to run; both = the paper's method beside ours (default both)")
    bv.add_argument("--depth", choices=DEPTH_SOURCES, default=None,
                    help="one depth source (default: the paper-versus-ours set)")
    bv.add_argument("--ablation", action="store_true", help="also run Table 2's ablations")
    bv.add_argument("--no-board-heights", action="store_true",
                    help="withhold the sign boards' heights (geometric depth: the ground line and the measuring leg "
                         "give the scale)")
    bv.add_argument("--limit", type=int, default=None, help="a seeded sample of N pairs")
    bv.add_argument("--workers", type=int, default=2, help="parallel worker processes (default 2)")
    _seed_option(bv, "the sample and every episode (episode seed = seed + pair index)")
    _out_option(bv, Path("runs/bench"), "folder for report.json, report.md, plot.png and the test-set cache")
    _json_option(bv, "one JSON object on stdout")
    bv.set_defaults(func=cmd_bench_viewpoint)


# Each command: its name, its line in `gope --help` and the function that adds its arguments.
_COMMANDS: tuple[tuple[str, str, Callable[[argparse.ArgumentParser], None]], ...] = (
    ("config", "validate robot configs", _config_arguments),
    ("plan", "plan the turn/drive/turn path from one POI observation", _plan_arguments),
    ("models", "list, verify or fetch the perception models; which scripts each recogniser reads", _models_arguments),
    ("sim", "the simulated street", _sim_arguments),
    ("dry-run", "run the whole agent on mock hardware in the simulated street", _dry_run_arguments),
    ("replay", "run perception again on a recorded dry-run's frames", _replay_arguments),
    ("run", "run the agent on the real robot", _run_arguments),
    ("hw", "hardware bring-up", _hw_arguments),
    ("poi", "add a POI (a sign) to a robot config, or capture its templates with the camera", _poi_arguments),
    ("bench", "benchmarks", _bench_arguments),
)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The whole command line; with `command`, only that command's arguments are added (the others still list with
    their help): building all of them is a sixth of `gope config check`'s time."""
    p = _Parser(
        prog="gope",
        description="GOPE: a lost robot finds a known sign, plans a turn/drive/turn path to the viewpoint in front "
                    "of it, drives there and relocalises. Runs on real hardware or on a simulated street.")
    p.add_argument("--version", action="version", version=f"gope {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, summary, add_arguments in _COMMANDS:
        parser = sub.add_parser(name, help=summary)
        if command is None or command == name:
            add_arguments(parser)
    return p


def _command_word(argv: Sequence[str]) -> str:
    """The command a command line names ('' for none): the first word that is not an option."""
    return next((arg for arg in argv if not arg.startswith("-")), "")


def _user_errors() -> tuple[type[BaseException], ...]:
    from agent.kernel.config_error import ConfigError
    from agent.kernel.interfaces import DeviceError

    errors: list[type[BaseException]] = [UsageError, ConfigError, DeviceError]
    try:
        from agent.perception.models import ModelError
        errors.append(ModelError)
    except ImportError:
        pass
    return tuple(errors)


def main(argv: Sequence[str] | None = None) -> int:
    argv = _join_signed_values(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_word(argv))
    args = parser.parse_args(argv)
    func: Callable[[argparse.Namespace], int] | None = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return EXIT_USAGE
    from agent.kernel import interrupts

    interrupts.install()
    try:
        for option in ("out", "model_dir"):
            if getattr(args, option, None) is not None:
                _usable_folder(Path(getattr(args, option)), "--" + option.replace("_", "-"))
        return func(args)
    except _user_errors() as exc:
        for line in str(exc).splitlines():  # a file with several mistakes: each on its own line
            print(f"gope: error: {line}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # `gope ... | head`: the reader has gone; say nothing more
        sys.stdout = open(os.devnull, "w")
        return 128 + signal.SIGPIPE
    except KeyboardInterrupt as exc:
        print(f"gope: {exc or 'interrupted'}; motors commanded to zero", file=sys.stderr)
        return interrupts.exit_status(exc)


if __name__ == "__main__":
    sys.exit(main())
