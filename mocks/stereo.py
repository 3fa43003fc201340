"""Stereo depth from a rectified horizontal pair: OpenCV's semi-global matcher, a texture check, sub-pixel refinement.

Real matching on rendered images, not ground truth. With the OAK-D's 7.5 cm baseline at 640 px and fx ~ 457 px, a
point 10 m away has only 3.4 px of disparity, so sub-pixel precision decides the accuracy at range. SGBM's own
sub-pixel fit is biased toward whole pixels, so on textured windows its disparity gets one Gauss-Newton step on
the image intensities (windowed least squares of left(x) - right(x - d)); on the rendered street that halves the
error on signs at 4-10 m (to about 1.3-2 %) for ~12 ms, where matching a horizontally stretched pair cost 3x the
time for less. Matches that fail SGBM's uniqueness, left-right or speckle checks, or lie in a window without
texture (the sky, blank walls), are holes: their depth is inf, never 0. Figures: `python -m agent.app.eval.measure_stereo`.
"""

from __future__ import annotations

import cv2
import numpy as np

from agent.kernel.interfaces import Intrinsics

# cv2.StereoSGBM returns disparity in 1/16 px fixed point.
SGBM_DISPARITY_SCALE = 16.0
# Texture is measured as the mean squared horizontal intensity gradient over a window (grey levels per px,
# squared; 3x3 Sobel / 8). Below MATCH_MIN_TEXTURE a match is a guess: on the renderer's images a sensor-noise-only
# sky scores about 0.36 (median) and 90 % of solid surfaces score above 0.44; SGBM still reports disparities
# there, spread in from textured neighbours. Below REFINE_MIN_TEXTURE the noise outweighs the texture and the
# sub-pixel refinement makes the disparity worse, so it keeps the matcher's value.
MATCH_MIN_TEXTURE = 0.4
REFINE_MIN_TEXTURE = 4.0


class StereoMatcher:
    """z-depth (metres, float32, inf for holes) from a rectified pair; the left image is the reference.

    `num_disparities` is the search range in pixels (the nearest depth seen is fx * baseline / num_disparities),
    `block_size` the matcher's window; `window_px` the square window of the texture check and the refinement;
    `min_texture` the texture a match needs (see MATCH_MIN_TEXTURE); `refine_iterations` Gauss-Newton steps
    (0: SGBM's own sub-pixel output; more than one step measured worse on noisy images).
    """

    def __init__(self, intrinsics: Intrinsics, baseline_m: float, num_disparities: int = 32, block_size: int = 9,
                 uniqueness_ratio: int = 10, speckle_window_px: int = 100,
                 refine_iterations: int = 1, window_px: int = 15, min_texture: float = MATCH_MIN_TEXTURE) -> None:
        if baseline_m <= 0:
            raise ValueError(f"StereoMatcher: baseline_m={baseline_m} must be > 0")
        if num_disparities <= 0 or num_disparities % 16:
            raise ValueError(f"StereoMatcher: num_disparities={num_disparities} must be a positive multiple of 16")
        if block_size < 1 or block_size % 2 == 0:
            raise ValueError(f"StereoMatcher: block_size={block_size} must be odd and >= 1")
        if refine_iterations < 0 or window_px < 1:
            raise ValueError(f"StereoMatcher: refine_iterations={refine_iterations} must be >= 0 and "
                             f"window_px={window_px} >= 1")
        self.intrinsics = intrinsics
        self.baseline_m = baseline_m
        self.refine_iterations = refine_iterations
        self.window = (window_px, window_px)
        self.min_texture = min_texture
        self._columns, self._rows = np.meshgrid(np.arange(intrinsics.width, dtype=np.float32),
                                                np.arange(intrinsics.height, dtype=np.float32))
        self._sgbm = cv2.StereoSGBM_create(
            minDisparity=0,
            numDisparities=num_disparities,
            blockSize=block_size,
            P1=8 * block_size**2,
            P2=32 * block_size**2,
            disp12MaxDiff=1,
            preFilterCap=63,
            uniquenessRatio=uniqueness_ratio,
            speckleWindowSize=speckle_window_px,
            speckleRange=1,
            mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )

    @property
    def min_depth_m(self) -> float:
        """The nearest depth inside the disparity search range."""
        return self.intrinsics.fx * self.baseline_m / self._sgbm.getNumDisparities()

    def disparity(self, left_bgr: np.ndarray, right_bgr: np.ndarray) -> np.ndarray:
        """Disparity in original-image pixels, float32 H x W, nan for holes."""
        expected = (self.intrinsics.height, self.intrinsics.width)
        for side, img in (("left", left_bgr), ("right", right_bgr)):
            if img.dtype != np.uint8 or img.ndim != 3 or img.shape[:2] != expected or img.shape[2] != 3:
                raise ValueError(f"StereoMatcher: the {side} image must be uint8 BGR {expected[1]}x{expected[0]}, "
                                 f"got {img.dtype} {img.shape}")
        left, right = (cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) for img in (left_bgr, right_bgr))
        raw = self._sgbm.compute(left, right)
        disp = raw.astype(np.float32) / SGBM_DISPARITY_SCALE
        disp[raw <= 0] = np.nan  # negative: no match; zero: at infinity, no depth either
        disp[self._texture(left) < self.min_texture] = np.nan
        return self._refine(left, right, disp.astype(np.float32))

    def _texture(self, grey: np.ndarray) -> np.ndarray:
        """Mean squared horizontal gradient over the window around each pixel."""
        dx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        return cv2.boxFilter(dx * dx, -1, self.window)

    def _refine(self, left: np.ndarray, right: np.ndarray, disp: np.ndarray) -> np.ndarray:
        """Gauss-Newton refinement of the disparity on the image intensities, over a window around each pixel.

        Minimises the windowed squared difference left(x) - right(x - d) in d, starting from SGBM's disparity.
        Pixels whose window has too little texture keep the matcher's value; so does a refinement that wanders more
        than a pixel (a window straddling a depth edge).
        """
        if self.refine_iterations == 0:
            return disp
        left_f = left.astype(np.float32)
        right_f = right.astype(np.float32)
        # The right image and its x-gradient, warped together in one remap per iteration.
        right_and_dx = cv2.merge([right_f, cv2.Sobel(right_f, cv2.CV_32F, 1, 0, ksize=3) / 8.0])
        matched = np.isfinite(disp)
        start = np.where(matched, disp, 0.0).astype(np.float32)
        d = start.copy()
        window = self.window
        min_energy = REFINE_MIN_TEXTURE * window[0] * window[1]
        textured = None
        for _ in range(self.refine_iterations):
            warped = cv2.remap(right_and_dx, self._columns - d, self._rows, cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REPLICATE)
            grad = warped[..., 1]
            grad[~matched] = 0.0  # holes carry no disparity to refine against
            num = cv2.boxFilter((left_f - warped[..., 0]) * grad, -1, window, normalize=False)
            den = cv2.boxFilter(grad * grad, -1, window, normalize=False)
            if textured is None:
                textured = matched & (den > min_energy)
            step = np.divide(num, den, out=np.zeros_like(num), where=textured)
            d -= np.clip(step, -0.5, 0.5)
        kept = textured & (np.abs(d - start) <= 1.0) & (d > 0)
        return np.where(kept, d, disp).astype(np.float32)

    def depth(self, left_bgr: np.ndarray, right_bgr: np.ndarray) -> np.ndarray:
        """z-depth = fx * baseline / disparity, in metres; inf where there is no match."""
        disp = self.disparity(left_bgr, right_bgr)
        depth = np.full(disp.shape, np.inf, np.float32)
        valid = np.isfinite(disp)
        depth[valid] = self.intrinsics.fx * self.baseline_m / disp[valid]
        return depth
