"""Synthetic street frames for the perception tests: signs drawn with cv2.putText on panels, warped into a
textured background with a known homography, so every sign's quad is known independently of the code under test.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

FONT = cv2.FONT_HERSHEY_DUPLEX


@dataclass(frozen=True)
class DrawnSign:
    text: str
    quad: np.ndarray       # 4 x 2 panel corners in the frame, tl tr br bl
    text_quad: np.ndarray  # 4 x 2 corners of the text's ink box in the frame, tl tr br bl


def textured_background(height: int, width: int, seed: int) -> np.ndarray:
    """A cluttered but text-free background: smooth colour blobs, fine noise, and a few bricks-like lines."""
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(40, 200, (height // 32 + 2, width // 32 + 2, 3)).astype(np.float32)
    img = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    img += rng.normal(0, 8, img.shape).astype(np.float32)
    for y in range(0, height, int(rng.integers(24, 40))):
        cv2.line(img, (0, y), (width - 1, y), (90, 90, 100), 1)
    return np.clip(img, 0, 255).astype(np.uint8)


def sign_panel(text: str, text_height_px: int = 60, color=(255, 255, 255), ink=(20, 20, 20),
               margin: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    """A front-on sign image and the corners of its text's ink box (tl tr br bl) in that image."""
    scale = text_height_px / 22.0  # Hershey duplex capitals are ~22 px tall at scale 1
    thickness = max(1, int(round(scale * 2)))
    (tw, th), base = cv2.getTextSize(text, FONT, scale, thickness)
    pad = int(margin * th) + 4
    panel = np.full((th + base + 2 * pad, tw + 2 * pad, 3), color, np.uint8)
    org = (pad, pad + th)
    cv2.putText(panel, text, org, FONT, scale, ink, thickness, cv2.LINE_AA)
    ink_mask = np.any(np.abs(panel.astype(int) - np.array(color)) > 60, axis=2)
    ys, xs = np.nonzero(ink_mask)
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    return panel, np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float32)


def place(frame: np.ndarray, panel: np.ndarray, text_box: np.ndarray, quad: np.ndarray, text: str) -> DrawnSign:
    """Warp `panel` into `frame` (in place) so its corners land on `quad`; returns where the sign and text are."""
    h, w = panel.shape[:2]
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    H = cv2.getPerspectiveTransform(src, quad.astype(np.float32))
    size = (frame.shape[1], frame.shape[0])
    warped = cv2.warpPerspective(panel, H, size, flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full((h, w), 255, np.uint8), H, size, flags=cv2.INTER_LINEAR)
    alpha = (mask.astype(np.float32) / 255.0)[..., None]
    frame[:] = (alpha * warped + (1 - alpha) * frame).astype(np.uint8)
    text_quad = cv2.perspectiveTransform(text_box.reshape(1, 4, 2), H).reshape(4, 2)
    return DrawnSign(text, quad.astype(np.float32), text_quad)


def frontal_quad(cx: float, cy: float, height: float, aspect: float) -> np.ndarray:
    w = height * aspect
    return np.array([[cx - w / 2, cy - height / 2], [cx + w / 2, cy - height / 2],
                     [cx + w / 2, cy + height / 2], [cx - w / 2, cy + height / 2]], np.float32)


def oblique_quad(cx: float, cy: float, left_height: float, right_height: float, width: float) -> np.ndarray:
    """A sign seen at an angle: vertical edges of different heights, both centred on row cy."""
    return np.array([[cx - width / 2, cy - left_height / 2], [cx + width / 2, cy - right_height / 2],
                     [cx + width / 2, cy + right_height / 2], [cx - width / 2, cy + left_height / 2]], np.float32)


def street_frame(signs: list[tuple[str, np.ndarray]], height: int = 480, width: int = 640, seed: int = 0,
                 colors: list[tuple[tuple[int, int, int], tuple[int, int, int]]] | None = None
                 ) -> tuple[np.ndarray, list[DrawnSign]]:
    """A frame with each (text, quad) sign drawn; colours cycle through readable panel/ink pairs."""
    palette = colors or [((255, 255, 255), (20, 20, 20)), ((30, 40, 160), (240, 240, 240)),
                         ((40, 120, 30), (250, 250, 250)), ((0, 200, 250), (30, 30, 30))]
    frame = textured_background(height, width, seed)
    drawn = []
    for i, (text, quad) in enumerate(signs):
        color, ink = palette[i % len(palette)]
        panel, text_box = sign_panel(text, color=color, ink=ink)
        drawn.append(place(frame, panel, text_box, quad, text))
    return frame, drawn
