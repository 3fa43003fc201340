"""Text detection with a DB (differentiable binarisation) ONNX model such as PP-OCRv4 det, at several scales.

Per scale: resize so both sides are multiples of 32, normalise to [-1, 1] (BGR kept, as the model was trained),
run the model to a text-probability map, binarise, take each region's min-area rectangle, score it by the mean
probability inside and grow it back to the full text extent ("unclip": DB predicts a shrunk kernel, a bar of
nearly even thickness, so the quad is a rotated rectangle; a sign's perspective is measured later from its ink).

Multi-scale (the paper runs several scales so that small, far text is found): the smallest scale runs on the whole
frame; each larger scale re-runs the model only on regions where the previous scale saw text-like activation that
it could not resolve into boxes of a comfortable height. That keeps the cost of an upscaled pass proportional to
the small-text area rather than to the whole frame (text that gives no response at all at the smallest scale,
below about 5 px, is then missed; `multiscale="full"` runs every scale on the whole frame instead). Boxes from all
scales are merged by non-maximum suppression on the quadrilaterals' IoU.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import onnxruntime as ort

UNCLIP_RATIO = 1.6       # DB's kernel-to-text growth (the value PP-OCR models are trained for)
MIN_KERNEL_SIDE_PX = 3   # smaller kernels (in model-map pixels) are noise
NMS_IOU = 0.5
MAX_CANDIDATES = 300
# Words of one line: at most this many joined, heights within this ratio, gaps up to this many text heights.
MAX_RUN_WORDS = 4
RUN_HEIGHT_RATIO = 1.6
RUN_GAP_HEIGHTS = 1.5
RUN_OVERLAP_SHARE = 0.3
# Larger-scale re-detection: regions whose text is shorter than this (frame pixels) at the previous scale,
# or activation that produced no box, are looked at again; margins keep the whole word in view.
RESOLVED_HEIGHT_PX = 12
PROPOSAL_SHARE = 0.1     # proposal threshold = detection threshold x this: any response at all
ROI_MARGIN_X_PX = 48     # a response may be one letter of a line: look well along the line
ROI_MARGIN_Y_PX = 16
MIN_PROPOSAL_AREA_PX = 1
REFINE_BUDGET = 1.0      # model-input pixels per larger scale, as a multiple of the frame's pixel count


@dataclass(frozen=True, eq=False)
class TextBox:
    """A detected text region: quad (4 x 2 float32, tl tr br bl, frame pixels), detection score, and, after
    recognition, the text read and its confidence."""

    quad: np.ndarray
    score: float
    scale: float
    text: str = ""
    text_score: float = 0.0

    @property
    def center(self) -> tuple[float, float]:
        c = self.quad.mean(axis=0)
        return float(c[0]), float(c[1])

    @property
    def height_px(self) -> float:
        """Mean length of the left and right edges (the sign's vertical edges)."""
        q = self.quad
        return float((np.linalg.norm(q[3] - q[0]) + np.linalg.norm(q[2] - q[1])) / 2.0)

    @property
    def width_px(self) -> float:
        q = self.quad
        return float((np.linalg.norm(q[1] - q[0]) + np.linalg.norm(q[2] - q[3])) / 2.0)

    def bounds(self) -> tuple[int, int, int, int]:
        """Integer x0, y0, x1, y1 (exclusive) of the quad's bounding box."""
        x0, y0 = np.floor(self.quad.min(axis=0)).astype(int)
        x1, y1 = np.ceil(self.quad.max(axis=0)).astype(int) + 1
        return int(x0), int(y0), int(x1), int(y1)


def _checked_mode(multiscale: str) -> str:
    if multiscale not in ("refine", "full"):
        raise ValueError(f"multiscale {multiscale!r}: expected 'refine' or 'full'")
    return multiscale


class TextDetector:
    """DB text detector over one reusable onnxruntime session."""

    def __init__(self, session: ort.InferenceSession, threshold: float = 0.3, box_threshold: float = 0.5,
                 min_text_height_px: float = 6.0, multiscale: str = "refine") -> None:
        self.multiscale = _checked_mode(multiscale)
        self.session = session
        self.input_name = session.get_inputs()[0].name
        self.threshold = threshold
        self.box_threshold = box_threshold
        self.min_text_height_px = min_text_height_px

    def detect(self, image: np.ndarray, scales: tuple[float, ...] = (1.0,), *,
               multiscale: str | None = None) -> list[TextBox]:
        """Text boxes in a BGR image, found at the given scales and merged; `multiscale` overrides the
        detector's mode for this call."""
        mode = _checked_mode(multiscale or self.multiscale)
        h, w = image.shape[:2]
        ordered = sorted(set(scales))
        boxes, prob = self._detect_region(image, (0, 0, w, h), ordered[0])
        found = list(boxes)
        for scale in ordered[1:]:
            regions = ([(0, 0, w, h)] if mode == "full"
                       else self._unresolved_regions(prob, boxes, scale))
            boxes, prob = [], np.zeros((h, w), np.float32)
            for roi in regions:
                region_boxes, region_prob = self._detect_region(image, roi, scale)
                boxes += region_boxes
                np.maximum(prob, region_prob, out=prob)
            found += boxes
        return merge_boxes(found)

    # --- one pass ------------------------------------------------------------------------------------------------

    def _detect_region(self, image: np.ndarray, roi: tuple[int, int, int, int],
                       scale: float) -> tuple[list[TextBox], np.ndarray]:
        """Boxes (frame coordinates) in one region at one scale, and the probability map over the region's
        frame pixels (zeros outside it)."""
        x0, y0, x1, y1 = roi
        crop = image[y0:y1, x0:x1]
        ch, cw = crop.shape[:2]
        th, tw = max(32, int(round(ch * scale / 32)) * 32), max(32, int(round(cw * scale / 32)) * 32)
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        resized = cv2.resize(crop, (tw, th), interpolation=interp)
        x = (resized.astype(np.float32) * (2.0 / 255.0) - 1.0).transpose(2, 0, 1)[None]
        prob = self.session.run(None, {self.input_name: x})[0].reshape(th, tw)
        sx, sy = tw / cw, th / ch
        boxes = []
        for quad, score in self._boxes_from_map(prob):
            quad = quad / np.array([sx, sy], np.float32) + np.array([x0, y0], np.float32)
            quad[:, 0] = np.clip(quad[:, 0], 0, image.shape[1] - 1)
            quad[:, 1] = np.clip(quad[:, 1], 0, image.shape[0] - 1)
            box = TextBox(quad.astype(np.float32), score, scale)
            if box.height_px >= self.min_text_height_px:
                boxes.append(box)
        full = np.zeros(image.shape[:2], np.float32)
        full[y0:y1, x0:x1] = cv2.resize(prob, (cw, ch), interpolation=cv2.INTER_LINEAR)
        return boxes, full

    def _boxes_from_map(self, prob: np.ndarray) -> list[tuple[np.ndarray, float]]:
        bitmap = cv2.dilate((prob > self.threshold).astype(np.uint8), np.ones((2, 2), np.uint8))
        contours, _ = cv2.findContours(bitmap, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
        out = []
        for contour in contours[:MAX_CANDIDATES]:
            rect = cv2.minAreaRect(contour)
            if min(rect[1]) < MIN_KERNEL_SIDE_PX:
                continue
            score = _mean_inside(prob, contour.reshape(-1, 2))
            if score < self.box_threshold:
                continue
            out.append((kernel_to_quad(rect), score))
        return out

    # --- multi-scale -----------------------------------------------------------------------------------------------

    def _unresolved_regions(self, prob: np.ndarray, boxes: list[TextBox],
                            scale: float) -> list[tuple[int, int, int, int]]:
        """Frame rectangles worth a look at `scale`: text-like activation of the previous pass that is not covered
        by a well-resolved box, smallest first, within the compute budget of one extra full-frame pass."""
        h, w = prob.shape
        active = (prob > self.threshold * PROPOSAL_SHARE).astype(np.uint8)
        for b in boxes:
            if b.height_px >= RESOLVED_HEIGHT_PX:
                cv2.fillPoly(active, [np.round(b.quad).astype(np.int32)], 0)
        n, _, stats, _ = cv2.connectedComponentsWithStats(active, connectivity=8)
        rects = [[max(0, x - ROI_MARGIN_X_PX), max(0, y - ROI_MARGIN_Y_PX),
                  min(w, x + bw + ROI_MARGIN_X_PX), min(h, y + bh + ROI_MARGIN_Y_PX)]
                 for x, y, bw, bh, area in stats[1:n] if area >= MIN_PROPOSAL_AREA_PX]
        budget = REFINE_BUDGET * h * w / scale**2
        chosen = []
        for r in sorted(_merge_rects(rects), key=lambda r: (r[2] - r[0]) * (r[3] - r[1])):
            area = (r[2] - r[0]) * (r[3] - r[1])
            if area > budget:
                break
            budget -= area
            chosen.append(r)
        return chosen


def kernel_to_quad(rect) -> np.ndarray:
    """Grow a DB kernel's min-area rectangle (map pixels) by the unclip distance to the text's extent: a quad
    tl tr br bl, its first edge along the axis closer to the image x axis (the reading direction)."""
    (cx, cy), (rw, rh), angle = rect
    a = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))], np.float32)
    if abs(a[0]) < abs(a[1]):
        a = np.array([-a[1], a[0]], np.float32)
        rw, rh = rh, rw
    if a[0] < 0:
        a = -a
    b = np.array([-a[1], a[0]], np.float32)  # a rotated +90° in image coordinates: points down
    d = rw * rh * UNCLIP_RATIO / (2.0 * (rw + rh))
    c = np.array([cx, cy], np.float32)
    half_w, half_h = rw / 2.0 + d, rh / 2.0 + d
    return np.array([c - half_w * a - half_h * b, c + half_w * a - half_h * b,
                     c + half_w * a + half_h * b, c - half_w * a + half_h * b], np.float32)


def _mean_inside(prob: np.ndarray, polygon: np.ndarray) -> float:
    x0, y0 = polygon.min(axis=0)
    x1, y1 = polygon.max(axis=0)
    mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
    cv2.fillPoly(mask, [(polygon - [x0, y0]).astype(np.int32)], 1)
    return float(cv2.mean(prob[y0:y1 + 1, x0:x1 + 1], mask)[0])


def quad_iou(p: np.ndarray, q: np.ndarray) -> float:
    """Intersection over union of two convex quads."""
    inter, _ = cv2.intersectConvexConvex(p.astype(np.float32), q.astype(np.float32))
    union = abs(cv2.contourArea(p.astype(np.float32))) + abs(cv2.contourArea(q.astype(np.float32))) - inter
    return float(inter / union) if union > 0 else 0.0


def merge_boxes(boxes: list[TextBox], iou: float = NMS_IOU) -> list[TextBox]:
    """Non-maximum suppression: keep the highest-scoring of boxes that overlap by more than `iou`."""
    kept: list[TextBox] = []
    for box in sorted(boxes, key=lambda b: b.score, reverse=True):
        if all(quad_iou(box.quad, k.quad) <= iou for k in kept):
            kept.append(box)
    return sorted(kept, key=lambda b: (b.center[1], b.center[0]))


def line_runs(boxes: list[TextBox], max_words: int = MAX_RUN_WORDS) -> list[TextBox]:
    """Every run of 2 to `max_words` boxes that follow one another on one text line, as one box: a sign's text
    is often found as separate words or pieces ("CAFEPA" "SCUCCI"). The run's quad spans its first box's left
    edge to its last box's right edge; its text is the words joined by spaces."""
    ordered = sorted(boxes, key=lambda b: b.center[0])
    following = {}
    for i, a in enumerate(ordered):
        nxt = [b for b in ordered[i + 1:] if _follows(a, b)]
        if nxt:
            following[id(a)] = min(nxt, key=lambda b: b.quad[:, 0].min())
    runs = []
    for start in ordered:
        run = [start]
        while id(run[-1]) in following and len(run) < max_words:
            run.append(following[id(run[-1])])
            first, last = run[0], run[-1]
            quad = np.array([first.quad[0], last.quad[1], last.quad[2], first.quad[3]], np.float32)
            chars = [max(1, len(b.text)) for b in run]
            runs.append(TextBox(quad, min(b.score for b in run), min(b.scale for b in run),
                                " ".join(b.text for b in run),
                                float(np.average([b.text_score for b in run], weights=chars))))
    return runs


def _follows(a: TextBox, b: TextBox) -> bool:
    """b continues a's line to the right: similar height, overlapping rows, a gap of at most a few letters."""
    ha, hb = a.height_px, b.height_px
    if max(ha, hb) > RUN_HEIGHT_RATIO * min(ha, hb):
        return False
    (_, ay0), (_, ay1) = a.quad.min(axis=0), a.quad.max(axis=0)
    (_, by0), (_, by1) = b.quad.min(axis=0), b.quad.max(axis=0)
    if min(ay1, by1) - max(ay0, by0) < 0.5 * min(ha, hb):
        return False
    gap = float(b.quad[:, 0].min() - a.quad[:, 0].max())
    mean_h = (ha + hb) / 2.0
    return -RUN_OVERLAP_SHARE * mean_h <= gap <= RUN_GAP_HEIGHTS * mean_h


def _merge_rects(rects: list[list[int]]) -> list[tuple[int, int, int, int]]:
    """Union overlapping rectangles until none overlap (each region is then run once)."""
    merged = [list(r) for r in rects]
    changed = True
    while changed:
        changed = False
        out: list[list[int]] = []
        for r in merged:
            for o in out:
                if r[0] < o[2] and o[0] < r[2] and r[1] < o[3] and o[1] < r[3]:
                    o[:] = [min(o[0], r[0]), min(o[1], r[1]), max(o[2], r[2]), max(o[3], r[3])]
                    changed = True
                    break
            else:
                out.append(r)
        merged = out
    return [tuple(r) for r in merged]
