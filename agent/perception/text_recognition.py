"""Text recognition with a CTC ONNX model such as PP-OCRv4 rec.

Each box is cut out of the frame with a perspective warp to an upright rectangle (so a sign seen at an angle reads
as if front-on), resized to the model's height keeping its aspect, normalised to [-1, 1] and padded on the right.
Crops are recognised in batches sorted by width, each batch padded to its widest member, so little compute goes
into padding. The output is decoded greedily: best class per time step, repeats collapsed, blanks dropped.
The character set is read from the model's own metadata (key "character"); class 0 is the CTC blank and the last
class a space, as PP-OCR models are exported.

A sign seen obliquely is foreshortened along its text line, which the rectangle a detector gives does not undo: at
60-70° off its normal its letters come out a third to a half as wide as tall, and the model, which emits one time
step per 8 input columns and was trained on letters of about their natural width, reads a few of them or none. So
each crop is also read stretched to STRETCH times its width, and the more confident of the two reads is kept.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import onnxruntime as ort

from agent.perception.models import ModelError
from agent.perception.scripts import CHARACTER_KEY
from agent.perception.text_detection import TextBox

INPUT_HEIGHT = 48
MIN_WIDTH = 16          # pixels at INPUT_HEIGHT; narrower crops are padded to this
MAX_WIDTH = 960         # pixels at INPUT_HEIGHT (an aspect of 20); longer lines are squeezed to fit
BATCH_SIZE = 8
MAX_PADDING = 0.15      # share of a batch's input that may be padding
# Each crop is read at its own aspect and this much wider. In 350 rendered views of each street (the search's fast
# pass), 1.5 x has the matcher accept 16 more of its reads of POI signs (423 -> 439), all seen 43-72° off their
# normal, none fewer, and still none of another sign; it doubles recognition's time (33 -> 62 ms of a 124 -> 134 ms
# perception step, `python -m agent.app.eval.measure_perception --frames 60`).
STRETCH = 1.5


class TextRecognizer:
    """CTC text recogniser over one reusable onnxruntime session."""

    def __init__(self, session: ort.InferenceSession, batch_size: int = BATCH_SIZE) -> None:
        self.session = session
        self.input_name = session.get_inputs()[0].name
        self.batch_size = batch_size
        meta = session.get_modelmeta().custom_metadata_map
        if CHARACTER_KEY not in meta:
            raise ModelError(f"text recognition model: no '{CHARACTER_KEY}' entry in its metadata, so its "
                             f"character set is unknown; use a PP-OCR recognition model exported with it")
        self.characters = ["<blank>"] + meta[CHARACTER_KEY].splitlines() + [" "]

    def recognize(self, image: np.ndarray, boxes: list[TextBox]) -> list[TextBox]:
        """The boxes with `text` and `text_score` (mean per-character probability, 0 when nothing was read): of the
        reads at the crop's own aspect and stretched by STRETCH, the more confident (ties: its own aspect)."""
        crops = [rectified_crop(image, b.quad) for b in boxes]
        widths = [input_width(c) for c in crops]
        # (crop, input width) of every read: each crop at its own aspect first, then stretched where that widens it
        jobs = list(enumerate(widths)) + [(i, wide) for i, w in enumerate(widths)
                                          if (wide := min(MAX_WIDTH, math.ceil(w * STRETCH))) > w]
        reads: list[tuple[str, float]] = [("", 0.0)] * len(jobs)
        for idx in width_batches([w for _, w in jobs], self.batch_size):
            batch_width = max(jobs[k][1] for k in idx)
            batch = np.zeros((len(idx), 3, INPUT_HEIGHT, batch_width), np.float32)
            for row, k in enumerate(idx):
                i, width = jobs[k]
                batch[row, :, :, :width] = normalised(crops[i], width)
            probs = self.session.run(None, {self.input_name: batch})[0]
            for row, k in enumerate(idx):
                reads[k] = self.decode(probs[row])
        results = reads[:len(boxes)]
        for (i, _), read in zip(jobs[len(boxes):], reads[len(boxes):]):
            if read[1] > results[i][1]:
                results[i] = read
        return [replace(b, text=t, text_score=s) for b, (t, s) in zip(boxes, results)]

    def decode(self, probs: np.ndarray) -> tuple[str, float]:
        """Greedy CTC decoding of one T x C probability sequence."""
        best = probs.argmax(axis=1)
        keep = best != 0
        keep[1:] &= best[1:] != best[:-1]
        if not keep.any():
            return "", 0.0
        classes = best[keep]
        if classes.max() >= len(self.characters):
            raise ModelError(f"text recognition model outputs {probs.shape[1]} classes but its character set has "
                             f"{len(self.characters)}: model and metadata do not belong together")
        text = "".join(self.characters[c] for c in classes)
        return text.strip(), float(probs[keep, classes].mean())


def width_batches(widths: list[int], batch_size: int) -> list[list[int]]:
    """Indices grouped into batches of similar width (sorted by width; a batch closes when it is full or when
    padding to the next crop would waste more than MAX_PADDING of its compute: on CPU a batch saves only
    per-call overhead, padding costs real work)."""
    batches: list[list[int]] = []
    for i in sorted(range(len(widths)), key=lambda i: widths[i]):
        if batches and len(batches[-1]) < batch_size and \
                sum(widths[j] for j in batches[-1]) + widths[i] >= (1 - MAX_PADDING) * widths[i] * (len(batches[-1]) + 1):
            batches[-1].append(i)
        else:
            batches.append([i])
    return batches


def rectified_crop(image: np.ndarray, quad: np.ndarray) -> np.ndarray:
    """The quad's content warped to an upright rectangle (tl tr br bl -> corners), edge pixels replicated."""
    width = max(2, int(round(max(np.linalg.norm(quad[1] - quad[0]), np.linalg.norm(quad[2] - quad[3])))))
    height = max(2, int(round(max(np.linalg.norm(quad[3] - quad[0]), np.linalg.norm(quad[2] - quad[1])))))
    dst = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float32)
    H = cv2.getPerspectiveTransform(quad.astype(np.float32), dst)
    return cv2.warpPerspective(image, H, (width, height), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)


def input_width(crop: np.ndarray) -> int:
    h, w = crop.shape[:2]
    return int(min(MAX_WIDTH, max(MIN_WIDTH, math.ceil(INPUT_HEIGHT * w / h))))


def normalised(crop: np.ndarray, width: int) -> np.ndarray:
    """3 x INPUT_HEIGHT x width float32 in [-1, 1] (BGR kept, as the model was trained)."""
    resized = cv2.resize(crop, (width, INPUT_HEIGHT), interpolation=cv2.INTER_LINEAR)
    return (resized.astype(np.float32) * (2.0 / 255.0) - 1.0).transpose(2, 0, 1)
