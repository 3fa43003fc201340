"""Perception for one frame: find the POI's sign and measure it.

detect text (multi-scale DB) -> recognise it (CTC; with `perception.fallback_reader`, the boxes it read empty or
doubtfully read again by a second recogniser, for the scripts its dictionary lacks) -> score every box against the
POI -> measure the best one if it reaches the acceptance score (bearing, z-depth, facade normal, height ratio) -> a
`Sighting` that says what was found, why not if not, and how long each stage took. `annotate` draws a sighting for
the run's images.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Iterable, Mapping

import cv2
import numpy as np

from agent.config import FallbackReaderConfig, PerceptionConfig
from agent.geometry import PoiObservation
from agent.perception.matching import EmbeddingModel, PoiMatch, PoiMatcher, PoiSpec
from agent.perception.measure import MeasureError, Measurement, measure_poi, poi_depth, sign_image
from agent.perception.model_hints import EMBEDDING_MODEL_HINT
from agent.perception.models import ModelError, ensure_models, onnx_session
from agent.perception.sources import DepthEstimator, NormalEstimator, SignGeometrySource
from agent.perception.tesseract_reader import TesseractReader, find_tesseract, unavailable
from agent.perception.text_detection import TextBox, TextDetector
from agent.perception.text_recognition import TextRecognizer, rectified_crop
from agent.kernel.interfaces import Frame

if TYPE_CHECKING:
    from agent.perception.geometric import GeometricDepth

__all__ = ["Perception", "PoiSpec", "Sighting", "annotate"]

TEMPLATE_MAX_SIDE_PX = 640  # templates are searched for text at most this large


@dataclass(frozen=True)
class Sighting:
    """What one frame showed of one POI.

    found: the POI's sign was matched (its observation may still be None when it could not be measured: see
    reason). boxes: every text box detected, with what was read. candidates: every box scored, best first.
    confidence: match score x measurement confidence, in [0, 1]."""

    poi: str
    found: bool
    reason: str
    boxes: list[TextBox]
    match: PoiMatch | None
    observation: PoiObservation | None
    confidence: float
    timings_ms: dict[str, float]
    candidates: list[PoiMatch] = field(default_factory=list)
    normal_method: str | None = None  # of a measured observation: see Measurement
    normal_confidence: float | None = None
    details: dict = field(default_factory=dict)  # the measurement's diagnostics
    scale_cue: str | None = None  # of a measured observation: see Measurement


class Perception:
    """Text detection, recognition, POI matching and measurement over sessions created once and reused."""

    def __init__(self, perception_cfg: PerceptionConfig, accept_score: float = 0.5, *,
                 depth: DepthEstimator | SignGeometrySource,
                 normals: NormalEstimator | None = None, models: Mapping[str, str | Path] | None = None,
                 fallback: SignGeometrySource | None = None, fallback_below: float = 0.0,
                 cross_check: float | None = None, vanishing: GeometricDepth | None = None,
                 known_names: Iterable[str] = ()) -> None:
        """`models` may give the model paths by name ("det", "rec", "embedding"); otherwise they come from the
        config (det_model, rec_model, embedding_model) or, for the OCR models, the verified model folder.
        `fallback` measures the sign by geometry where the depth source cannot (no valid depth on it, no facade
        beside it) or measures it with a confidence under `fallback_below` and geometry does better; with
        `cross_check`, a confident measurement whose z-depth geometry, confident too, puts more than that share
        away is replaced by geometry's (a network's scale is what it gets wrong most). `vanishing` (a geometric
        source) gives a depth source's fitted facade normal a rival from the facade's lines. The config's
        `fallback_reader`, when set, must be usable here: ModelError otherwise, before any model is loaded.
        `known_names`: the text of every POI the robot knows, so that matching weighs the words that tell them
        apart."""
        cfg = perception_cfg
        self.fallback_reader = _fallback_reader(cfg.fallback_reader) if cfg.fallback_reader else None
        paths = dict(models or {})
        for name, configured in (("det", cfg.det_model), ("rec", cfg.rec_model)):
            if name not in paths and configured:
                paths[name] = configured
        if "det" not in paths or "rec" not in paths:
            fetched = ensure_models(cfg.model_dir)
            paths.setdefault("det", fetched["det"])
            paths.setdefault("rec", fetched["rec"])
        if "embedding" not in paths and cfg.embedding_model:
            paths["embedding"] = cfg.embedding_model
        self.cfg = cfg
        self.accept_score = accept_score
        self.depth = depth
        self.normals = normals
        self.fallback, self.fallback_below, self.cross_check = fallback, fallback_below, cross_check
        self.vanishing = vanishing
        self.detector = TextDetector(onnx_session(paths["det"], "text detection model"), cfg.detection_threshold,
                                     cfg.box_threshold, cfg.min_text_height_px, cfg.multiscale)
        self.recognizer = TextRecognizer(onnx_session(paths["rec"], "text recognition model"))
        embedding = (EmbeddingModel(onnx_session(paths["embedding"], "embedding model", EMBEDDING_MODEL_HINT))
                     if "embedding" in paths else None)
        self.matcher = PoiMatcher(accept_score, embedding, find_text=self._template_text, known_names=known_names)

    def observe(self, frame: Frame, poi: PoiSpec, *, thorough: bool = False) -> Sighting:
        """Find and measure `poi` in `frame`; `thorough` runs every detection scale on the whole frame, whatever
        the config's multiscale mode (slower; finds text too small for the smallest scale to respond to).
        Raises ValueError for a frame that is not a usable image."""
        image = _checked_image(frame)
        timings: dict[str, float] = {}
        clock = _Stopwatch(timings)
        with clock("detect"):
            boxes = self.detector.detect(image, self.cfg.detection_scales, multiscale="full" if thorough else None)
        if not boxes:
            return Sighting(poi.name, False, "no text in frame", [], None, None, 0.0, timings)
        with clock("recognize"):
            boxes = self.recognizer.recognize(image, boxes)
        if self.fallback_reader is not None:
            with clock("read_again"):
                boxes = self._read_again(image, boxes)
        with clock("match"):
            candidates = self.matcher.match(image, boxes, poi)
            best = self.matcher.best(candidates)
        if best is None:
            top = candidates[0]
            reason = (f"best candidate {top.text!r} scored {top.score:.2f} < {self.accept_score:.2f}"
                      if top.text else f"no readable text in frame ({len(boxes)} box(es), none read)")
            return Sighting(poi.name, False, reason, boxes, None, None, 0.0, timings, candidates)
        try:
            m = self._measure(frame, image, best, poi, clock)
        except MeasureError as exc:
            reason = f"matched {best.text!r} (score {best.score:.2f}) but {exc}"
            return Sighting(poi.name, True, reason, boxes, best, None, 0.0, timings, candidates)
        reason = f"matched {best.text!r} (score {best.score:.2f})"
        return Sighting(poi.name, True, reason, boxes, best, m.observation, best.score * m.confidence, timings,
                        candidates, m.normal_method, m.normal_confidence, m.details, m.scale_cue)

    def _read_again(self, image: np.ndarray, boxes: list[TextBox]) -> list[TextBox]:
        """The boxes read empty or less confidently than `fallback_reader.below`, read by the fallback reader;
        its read is kept where it is the more confident (on a Latin sign a Hangul reader's misreads score low)."""
        doubtful = [i for i, b in enumerate(boxes) if b.text_score < self.cfg.fallback_reader.below]
        reads = self.fallback_reader.read([rectified_crop(image, boxes[i].quad) for i in doubtful])
        boxes = list(boxes)
        for i, (text, score) in zip(doubtful, reads):
            if text and score > boxes[i].text_score:
                boxes[i] = replace(boxes[i], text=text, text_score=score)
        return boxes

    def measure_candidate(self, frame: Frame, candidate: PoiMatch, poi: PoiSpec) -> Measurement | None:
        """A box that was not accepted, measured as if it were the POI's sign (None when it cannot be): where to
        look from to read it. But for the board's height: the box may be another sign's, and the POI's height on
        another board is a wrong scale (a geometric source then scales by the ground, which errs near)."""
        try:
            return self.measure(frame, candidate, replace(poi, sign_height_m=None))
        except MeasureError:
            return None

    def measure(self, frame: Frame, match: PoiMatch, poi: PoiSpec) -> Measurement:
        """A matched box measured as the POI's sign. Raises MeasureError when it cannot be."""
        return self._measure(frame, _checked_image(frame), match, poi, _Stopwatch({}))

    def _measure(self, frame: Frame, image: np.ndarray, match: PoiMatch, poi: PoiSpec, clock: "_Stopwatch"
                 ) -> Measurement:
        if self.fallback is None:
            return self._measure_with(self.depth, frame, image, match, poi, clock)
        try:
            first = self._measure_with(self.depth, frame, image, match, poi, clock)
        except MeasureError as exc:
            first, why = None, str(exc)
        else:
            if first.confidence >= self.fallback_below:
                return first if self.cross_check is None else self._cross_checked(first, frame, image, match, poi,
                                                                                   clock)
            why = f"confidence {first.confidence:.2f} < {self.fallback_below:.2f}"
        try:
            second = self._measure_with(self.fallback, frame, image, match, poi, clock)
        except MeasureError as exc:
            if first is None:
                raise MeasureError(f"{why}; by geometry: {exc}") from None
            return first
        if first is not None and first.confidence >= second.confidence:
            return first
        return replace(second, details={**second.details, "fell_back_from": f"{self.depth.name}: {why}"})

    def _cross_checked(self, first: Measurement, frame: Frame, image: np.ndarray, match: PoiMatch, poi: PoiSpec,
                       clock: "_Stopwatch") -> Measurement:
        """`first` checked against geometry's z-depth: geometry's measurement where both are confident and their
        depths are more than `cross_check` apart; `first` otherwise. `details.cross_check` says what was compared."""
        try:
            second = self._measure_with(self.fallback, frame, image, match, poi, clock)
        except MeasureError as exc:
            return replace(first, details={**first.details, "cross_check": f"no geometry to check against: {exc}"})
        z1, z2 = first.observation.z_depth, second.observation.z_depth
        check = {"z_depth_m": z1, "geometric_z_depth_m": z2, "geometric_confidence": second.confidence}
        if abs(math.log(z1 / z2)) <= math.log1p(self.cross_check) or second.confidence < self.fallback_below:
            return replace(first, details={**first.details, "cross_check": check})
        return replace(second, details={**second.details, "cross_check": check, "fell_back_from":
                                        f"{self.depth.name}: z-depth {z1:.2f} m, geometry's {z2:.2f} m"})

    def _measure_with(self, source: DepthEstimator | SignGeometrySource, frame: Frame, image: np.ndarray,
                      match: PoiMatch, poi: PoiSpec, clock: "_Stopwatch") -> Measurement:
        with clock("depth"):
            depth, geometry, normals, vanishing = None, None, None, None
            if isinstance(source, SignGeometrySource):  # measures the sign itself, in "measure"
                geometry = functools.partial(source.sign_geometry, frame, board_height_m=poi.sign_height_m)
            else:
                depth = source.depth(frame)
                if self.vanishing is not None:
                    vanishing = functools.partial(self.vanishing.facade_normal, frame)
            if self.normals is not None and source is self.depth:  # geometry has its own normal
                normals = self.normals.normals(frame)
        with clock("measure"):
            return measure_poi(image, depth, frame.intrinsics, match.box.quad, normals, self.matcher.sign_to_text(poi),
                               geometry, vanishing)

    def candidate_range_m(self, frame: Frame, candidate: PoiMatch) -> float | None:
        """z-depth of a candidate box that was not accepted (median over the box; for a sign-geometry source, from
        the ground line under it), None where there is none."""
        if isinstance(self.depth, SignGeometrySource):
            try:
                return self.depth.sign_geometry(frame, sign_image(_checked_image(frame), candidate.box.quad),
                                                None).z_depth_m
            except ValueError:
                return None
        try:
            return poi_depth(self.depth.depth(frame), candidate.box.quad)[0]
        except MeasureError:
            return None

    def _template_text(self, template: np.ndarray) -> list[TextBox]:
        """Text boxes of a template, searched at most TEMPLATE_MAX_SIDE_PX large, in template pixels."""
        k = min(1.0, TEMPLATE_MAX_SIDE_PX / max(template.shape[:2]))
        small = template if k == 1.0 else cv2.resize(template, None, fx=k, fy=k, interpolation=cv2.INTER_AREA)
        padded, offset = _pad_for_detection(small)
        boxes = self.detector.detect(padded, (1.0,))
        return [TextBox(((b.quad - offset) / k).astype(np.float32), b.score, b.scale) for b in boxes]


def _fallback_reader(cfg: FallbackReaderConfig) -> TesseractReader:
    """The configured second recogniser, checked now: a run that would read nothing with it stops at start-up."""
    setup = find_tesseract()
    problem = unavailable(setup, cfg.languages)
    if problem is not None:
        raise ModelError(f"perception.fallback_reader (kind {cfg.kind}, languages {list(cfg.languages)}): {problem}")
    return TesseractReader(setup, cfg.languages)


def _pad_for_detection(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A template is the sign edge to edge; a border of its own edge colour lets the detector see text that
    reaches the edges as text in a scene."""
    pad = max(8, image.shape[0] // 4)
    return cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_REPLICATE), np.array([pad, pad], np.float32)


def _checked_image(frame: Frame) -> np.ndarray:
    if not isinstance(frame, Frame):
        raise ValueError(f"perception needs a Frame, got {type(frame).__name__}")
    image = frame.color
    if not isinstance(image, np.ndarray):
        raise ValueError(f"frame.color must be a numpy image, got {type(image).__name__}")
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"frame.color must be H x W x 3 uint8 BGR, got shape {image.shape} dtype {image.dtype}")
    h, w = image.shape[:2]
    if h < 32 or w < 32:
        raise ValueError(f"frame.color is {w}x{h}: too small to look for text (at least 32 x 32)")
    intr = frame.intrinsics
    if (intr.width, intr.height) != (w, h):
        raise ValueError(f"frame intrinsics are for {intr.width}x{intr.height} but the image is {w}x{h}")
    return image


class _Stopwatch:
    def __init__(self, timings: dict[str, float]) -> None:
        self.timings = timings

    def __call__(self, stage: str) -> "_Stopwatch":
        self.stage = stage
        return self

    def __enter__(self) -> None:
        self.start = time.perf_counter()

    def __exit__(self, *exc) -> None:
        self.timings[self.stage] = (time.perf_counter() - self.start) * 1000.0


GREY, GREEN, ORANGE, WHITE, BLACK = (160, 160, 160), (40, 200, 40), (0, 140, 255), (255, 255, 255), (0, 0, 0)


def annotate(image: np.ndarray, sighting: Sighting) -> np.ndarray:
    """A copy of `image` with every text box, what was read and its score against the POI, the match in green,
    and a header line saying what was found."""
    out = image.copy()
    scores = {id(c.box): c.score for c in sighting.candidates}
    matched = sighting.match.box if sighting.match else None
    for box in sighting.boxes:
        if box is not matched:
            _draw_box(out, box, scores.get(id(box)), ORANGE if box.text else GREY, 1)
    if matched is not None:  # drawn last, on top; it may be a run of several boxes
        _draw_box(out, matched, sighting.match.score, GREEN, 3)
    _label(out, f"{sighting.poi}: {'FOUND' if sighting.found else 'not found'} - {_ascii(sighting.reason)}",
           (6, 18), GREEN if sighting.found else WHITE)
    if sighting.observation is not None:
        o = sighting.observation
        _label(out, f"z {o.z_depth:.2f} m, bearing {np.degrees(o.bearing):+.1f} deg, normal ({o.normal[0]:+.2f}, "
                    f"{o.normal[1]:+.2f}), height ratio {o.height_ratio:.3f}, confidence {sighting.confidence:.2f}",
               (6, 36), GREEN)
    return out


def _draw_box(image: np.ndarray, box: TextBox, score: float | None, colour: tuple[int, int, int],
              thickness: int) -> None:
    cv2.polylines(image, [np.round(box.quad).astype(np.int32)], True, colour, thickness, cv2.LINE_AA)
    label = _ascii(box.text) + (f" {score:.2f}" if score is not None else "")
    x0, y0 = np.round(box.quad.min(axis=0)).astype(int)
    _label(image, label, (int(x0), max(12, int(y0) - 4)), colour)


def _label(image: np.ndarray, text: str, origin: tuple[int, int], colour: tuple[int, int, int]) -> None:
    """Text on a dark band, readable on any background."""
    (w, h), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    x, y = origin
    cv2.rectangle(image, (x - 2, y - h - 3), (x + w + 2, y + base), BLACK, cv2.FILLED)
    cv2.putText(image, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)


def _ascii(text: str) -> str:
    """Hershey fonts draw ASCII only."""
    return "".join(c if 32 <= ord(c) < 127 else "?" for c in text)
