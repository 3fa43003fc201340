"""`gope poi capture`: template images of a POI's sign from the robot's own camera, added to its config.

The camera the config names takes a few frames, the user moving the robot or the camera to another angle between
them (the base is never opened, let alone driven). In each frame perception finds the text box that matches the
POI, as a run would; the template is the sign's board around that text (`sign_crop`), since the matcher takes a
template's height over its text's for the sign's height over its text's, and that ratio sets the planned distance.
"""

from __future__ import annotations

import dataclasses
import itertools
import re
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import cv2
import numpy as np

from agent.app.assembly import make_camera, make_perception
from agent.app.poi_edit import add_templates, poi_index, template_reference
from agent.app.real_run import poi_specs_from_config
from agent.app.robot_config import load_robot_config
from agent.kernel.config_error import MISSING, ConfigError, display_path
from agent.kernel.interfaces import Frame
from agent.perception.models import ensure_models
from agent.perception.pipeline import Sighting, annotate

PAUSE_S = 0.5            # between frames when nobody is asked to move the camera
STALE_FRAMES = 4         # a USB camera buffers this many frames while it waits: read past them
BOARD_COLOUR_TOLERANCE = 40.0  # BGR distance from the board's colour that is still the board (noise, shading)
BOARD_LINE_SHARE = 0.1   # a line outside the text is still the board while this share of it has the board's colour
MAX_GROWTH = 1.5         # text heights the board may reach beyond the text box on each side
# Kept around the board, in text box heights (at least MIN_MARGIN_PX): a border stroke round the board (common) and
# a few pixels of surround, against which the matcher finds the sign's edges.
MARGIN_SHARE = 0.2
MIN_MARGIN_PX = 3


def capture(config_path: Path, name: str, *, frames: int, out_dir: Path | None,
            ask: Callable[[str], str] | None, echo: Callable[[str], None] | None) -> dict[str, Any]:
    """Take `frames` frames, save the POI's sign from each frame it is found in, add them to the config.
    `ask(prompt)` waits for the user between frames (None: a short pause instead)."""
    cfg = load_robot_config(config_path)
    poi_index(cfg, name)  # an unknown name is refused before the camera opens
    spec = poi_specs_from_config(cfg)[0][name]
    p = cfg.perception
    if not (p.det_model and p.rec_model):  # said now, in one line, rather than fetched in the middle of a capture
        ensure_models(cfg.resolve(p.model_dir) if p.model_dir else None, fetch=False)
    # Nothing is measured, so no depth is needed: the geometric source loads no model (a robot's depth model may
    # not be in place yet when its signs are first captured).
    perception = make_perception(cfg.with_overrides(depth_source="geometric"), simulated=False)
    folder = out_dir if out_dir is not None else cfg.resolve("templates") / slug(name)
    numbers = _free_numbers(folder)
    report: dict[str, Any] = {"config": str(config_path), "poi": name, "frames": []}
    with make_camera(cfg) as camera:
        for k in range(1, frames + 1):
            if k > 1:
                ask = _wait(ask, f"frame {k} of {frames}: move the robot or the camera so that it sees the sign from "
                                 "another angle (this command never drives the base), then press Enter: ")
            frame = _fresh_frame(camera)
            sighting = perception.observe(frame, spec, thorough=True)  # a one-off: finding it beats speed
            entry: dict[str, Any] = {"frame": k, "found": sighting.found, "reason": sighting.reason}
            if sighting.found:  # what was matched, not how it measured (with a stand-in depth source)
                match = sighting.match
                entry["reason"] = f"matched {match.text!r} (score {match.score:.2f})"
                shown = dataclasses.replace(sighting, observation=None, reason=entry["reason"])
                entry.update(_save_sign(frame.color, shown, folder / f"{next(numbers)}.png", config_path))
            report["frames"].append(entry)
            if echo:
                echo(_describe(entry))
    references = [e["template"] for e in report["frames"] if e["found"]]
    if not references:
        return {**report, "outcome": "failed", "templates": [],
                "reason": f"the sign of {name!r} (text {spec.text!r}) is in none of the {frames} frame(s): point "
                          "the camera at it"}
    add_templates(config_path, name, references)
    if echo:
        echo(f"{config_path}: {len(references)} template(s) added to POI {name!r}")
    return {**report, "outcome": "captured", "reason": "", "templates": references}


def _save_sign(image: np.ndarray, sighting: Sighting, path: Path, config_path: Path) -> dict[str, Any]:
    """The matched sign cropped to its board at `path`, and beside it a preview of the frame with what was matched
    and what was kept; what the report says of them."""
    template, rect, board = sign_crop(image, sighting.match.box.quad)
    preview = annotate(image, sighting)
    cv2.rectangle(preview, rect[:2], (rect[2] - 1, rect[3] - 1), (255, 255, 255), 1)
    preview_path = path.with_name(f"preview_{path.name}")
    _write_png(path, template)
    _write_png(preview_path, preview)
    return {"template": template_reference(config_path, path), "preview": str(preview_path), "sign_board": board}


def _describe(entry: dict[str, Any]) -> str:
    if not entry["found"]:
        return f"frame {entry['frame']}: sign not found: {entry['reason']}"
    board = "" if entry["sign_board"] else " (no sign board found around the text: the template is the text)"
    return (f"frame {entry['frame']}: {entry['reason']}: template {entry['template']}{board}, preview "
            f"{display_path(entry['preview'])}")


def sign_crop(image: np.ndarray, quad: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int, int], bool]:
    """The sign around the text in `quad`: its board, grown from the text box while the lines beyond it keep the
    colour of the box's rim, plus a margin; the crop, its x0, y0, x1, y1 (exclusive) and whether a board was
    found. A board that runs further than MAX_GROWTH text heights or off the image (text on a wall, a cut sign)
    is none: the crop is then the text box and its margin."""
    h, w = image.shape[:2]
    x0, y0 = np.clip(np.floor(quad.min(axis=0)).astype(int), 0, (w - 1, h - 1))
    x1, y1 = np.clip(np.ceil(quad.max(axis=0)).astype(int) + 1, (x0 + 1, y0 + 1), (w, h))
    rim = np.concatenate([image[y0, x0:x1], image[y1 - 1, x0:x1], image[y0:y1, x0], image[y0:y1, x1 - 1]])
    board = np.median(rim.astype(np.float32), axis=0)  # the text box's margin is mostly the board

    def is_board(line: np.ndarray) -> bool:
        distance = np.linalg.norm(line.astype(np.float32) - board, axis=-1)
        return float(np.mean(distance < BOARD_COLOUR_TOLERANCE)) >= BOARD_LINE_SHARE

    reach = int(round(MAX_GROWTH * (y1 - y0)))

    def grow(start: int, step: int, end: int, line: Callable[[int], np.ndarray]) -> int | None:
        """The first line from `start` on that is no longer the board; None when `end` (the reach, or the image's
        edge) comes first."""
        i = start
        while i != end and is_board(line(i)):
            i += step
        return None if i == end else i

    # sideways along the text's rows first, then up and down over the whole width found (a sign seen at an angle
    # is taller at its near end than over its text)
    left = grow(x0 - 1, -1, max(-1, x0 - 1 - reach), lambda x: image[y0:y1, x])
    right = grow(x1, 1, min(w, x1 + reach), lambda x: image[y0:y1, x])
    columns = slice(x0 if left is None else left + 1, x1 if right is None else right)
    top = grow(y0 - 1, -1, max(-1, y0 - 1 - reach), lambda y: image[y, columns])
    bottom = grow(y1, 1, min(h, y1 + reach), lambda y: image[y, columns])
    found = None not in (left, top, right, bottom)
    bx0, by0, bx1, by1 = (left + 1, top + 1, right, bottom) if found else (x0, y0, x1, y1)
    margin = max(MIN_MARGIN_PX, round(MARGIN_SHARE * (y1 - y0)))
    rect = (int(max(0, bx0 - margin)), int(max(0, by0 - margin)), int(min(w, bx1 + margin)), int(min(h, by1 + margin)))
    return image[rect[1]:rect[3], rect[0]:rect[2]].copy(), rect, found


def slug(name: str) -> str:
    """A POI name as a folder name: lower case, each run of other characters than letters and digits one '-'
    (letters of any script stay: `롯데 Tour` is `롯데-tour`)."""
    return re.sub(r"[\W_]+", "-", name.lower()).strip("-") or "poi"


def _wait(ask: Callable[[str], str] | None, prompt: str) -> Callable[[str], str] | None:
    """Wait for the user; without one (no terminal, --yes) pause a moment. Returns who to ask next time."""
    if ask is not None:
        try:
            ask(prompt)
            return ask
        except EOFError:  # stdin ended: nobody to wait for from now on
            pass
    time.sleep(PAUSE_S)
    return None


def _fresh_frame(camera) -> Frame:
    """A frame taken now, not one the camera buffered while the user was moving it."""
    for _ in range(STALE_FRAMES):
        camera.read()
    return camera.read()


def _free_numbers(folder: Path) -> Iterator[int]:
    """Template numbers after those already in `folder`: a capture adds to an earlier one's, never over them."""
    taken = [int(m.group(1)) for f in (folder.iterdir() if folder.is_dir() else ())
             if (m := re.fullmatch(r"(\d+)\.png", f.name))]
    return itertools.count(max(taken, default=0) + 1)


def _write_png(path: Path, image: np.ndarray) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        written = cv2.imwrite(str(path), image)
    except OSError as exc:
        raise ConfigError(str(path.parent), "", MISSING, f"cannot hold the templates ({exc.strerror or exc})") from None
    if not written:
        raise ConfigError(str(path), "", MISSING, "could not be written")
