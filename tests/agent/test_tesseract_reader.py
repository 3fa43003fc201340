"""The optional fallback reader, Tesseract: it reads Hangul words rendered in several fonts, sizes and colours;
its languages' dictionaries; and in the pipeline a Hangul POI is found on a rendered sign only with it, while Latin
signs keep the main recogniser's reads. Missing pieces are one clear error naming the key and the fix.

Needs the `tesseract` program with its Korean data and a Hangul font (Debian: tesseract-ocr tesseract-ocr-kor
fonts-nanum). Without them the tests skip, saying why; with GOPE_REQUIRE_TESSERACT=1 (set by .ci/run, which
installs them) they fail instead."""

from __future__ import annotations

import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from agent.config import FallbackReaderConfig, PerceptionConfig
from agent.kernel.interfaces import Frame, Intrinsics
from agent.perception.depth import FrameDepth
from agent.perception.models import ModelError, ensure_models
from agent.perception.pipeline import Perception, PoiSpec
from agent.perception.scripts import scripts_of
from agent.perception.tesseract_reader import (TesseractReader, TesseractSetup, find_tesseract, language_dictionary,
                                               unavailable)
from agent.perception.text_detection import quad_iou
from agent.perception.text_normalize import normalize_text, text_similarity
from agent.app.eval.scenes import frontal_quad, oblique_quad, place, street_frame, textured_background
from tests.agent.test_facade import plane_depth

FONT_DIR = Path("/usr/share/fonts/truetype/nanum")  # Debian fonts-nanum
# Four families: gothic (sans), myeongjo (serif), square, rounded.
FONTS = ("NanumGothic.ttf", "NanumMyeongjo.ttf", "NanumSquareB.ttf", "NanumSquareRoundR.ttf")
WORDS = ("카페", "편의점", "스타벅스", "김밥천국")
PANELS = (((255, 255, 255), (20, 20, 20)), ((150, 40, 30), (240, 240, 240)))  # BGR panel, ink
INTR = Intrinsics.from_fov(640, 480, math.radians(70))


def required(problem: str | None) -> None:
    """Skip for a missing piece, or fail where CI installed them (GOPE_REQUIRE_TESSERACT=1)."""
    if problem is None:
        return
    if os.environ.get("GOPE_REQUIRE_TESSERACT") == "1":
        pytest.fail(f"GOPE_REQUIRE_TESSERACT=1, but {problem}")
    pytest.skip(problem)


@pytest.fixture(scope="module")
def setup() -> TesseractSetup:
    found = find_tesseract()
    required(unavailable(found, ["kor"]))
    return found


@pytest.fixture(scope="module")
def draw():
    """hangul_panel(text, font, text_height_px, colours) -> (BGR panel, its ink box tl tr br bl), as
    scenes.sign_panel draws Latin signs."""
    missing = [f for f in FONTS if not (FONT_DIR / f).is_file()]
    required(f"no Hangul font {', '.join(missing)} in {FONT_DIR} (apt-get install fonts-nanum)" if missing else None)

    def hangul_panel(text: str, font: str, text_height_px: int = 48, colours=PANELS[0]):
        face = cv2.FontFace(str(FONT_DIR / font))  # OpenCV >= 5 draws TrueType faces, as mocks.textures does
        x, y, width, height = cv2.getTextSize((4096, 4096), text, (0, 0), face, text_height_px)
        pad = int(0.45 * height) + 4
        colour, ink = colours
        panel = np.full((height + 2 * pad, width + 2 * pad, 3), colour, np.uint8)
        cv2.putText(panel, text, (pad - x, pad - y), ink, face, text_height_px)
        ys, xs = np.nonzero(np.any(np.abs(panel.astype(int) - np.array(colour)) > 60, axis=2))
        box = np.array([[xs.min(), ys.min()], [xs.max() + 1, ys.min()], [xs.max() + 1, ys.max() + 1],
                        [xs.min(), ys.max() + 1]], np.float32)
        return panel, box

    return hangul_panel


def test_reads_hangul_words_in_several_fonts_sizes_and_colours(setup, draw):
    cases = [(w, f, (28, 48)[(i + j) % 2], PANELS[j % 2]) for i, w in enumerate(WORDS) for j, f in enumerate(FONTS)]
    reads = TesseractReader(setup, ("kor",)).read([draw(w, f, px, c)[0] for w, f, px, c in cases])  # one process
    exact = [normalize_text(text) == normalize_text(w) for (text, _), (w, *_) in zip(reads, cases)]
    assert sum(exact) >= 0.9 * len(cases), [(text, w) for (text, _), (w, *_) in zip(reads, cases)]
    assert all(text_similarity(text, w) >= 0.5 for (text, _), (w, *_) in zip(reads, cases))
    assert all(0.5 < score <= 1.0 for (_, score), ok in zip(reads, exact) if ok)


def test_nothing_to_read_is_empty_with_zero_confidence(setup):
    flat, tiny = np.full((40, 120, 3), 128, np.uint8), np.zeros((2, 2, 3), np.uint8)
    reader = TesseractReader(setup, ("kor",))
    assert [text for text, score in reader.read([flat, tiny]) if score > 0] == []
    assert reader.read([]) == []
    with pytest.raises(ValueError, match="H x W x 3 uint8"):
        reader.read([np.zeros((20, 20), np.uint8)])


def test_the_korean_dictionary_holds_hangul_syllables(setup):
    dictionary = language_dictionary(setup.traineddata("kor"))
    assert scripts_of(dictionary)["Hangul"] > 1000 and {"카", "페", "편", "의", "점"} <= set(dictionary)
    assert not {"NULL", "Joined"} & set(dictionary)  # Tesseract's markers are no characters


def test_missing_pieces_name_the_fix(setup, tmp_path):
    assert "apt-get install tesseract-ocr tesseract-ocr-kor" in unavailable(None, ["kor"])
    problem = unavailable(setup, ["kor", "chi_sim"])
    assert "no chi_sim language data" in problem and "apt-get install tesseract-ocr-chi-sim" in problem
    (tmp_path / "old.traineddata").write_bytes(b"\x02\x00\x00\x00" + (-1).to_bytes(8, "little", signed=True) * 2)
    legacy = TesseractSetup(setup.binary, tmp_path, ("old",))
    assert "has no LSTM model" in unavailable(legacy, ["old"])
    with pytest.raises(ModelError) as info:  # at start-up, before any model loads
        Perception(PerceptionConfig(fallback_reader=FallbackReaderConfig("tesseract", ("kor", "xx_nowhere"))),
                   depth=FrameDepth("sim"), models={"det": "nowhere.onnx", "rec": "nowhere.onnx"})
    assert str(info.value).startswith("perception.fallback_reader (kind tesseract, languages ['kor', 'xx_nowhere'])")
    assert "apt-get install tesseract-ocr-xx-nowhere" in str(info.value)


# --- in the pipeline -------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def perceptions(setup):
    models = ensure_models()
    plain = Perception(PerceptionConfig(), 0.5, depth=FrameDepth("sim"), models=models)
    hangul = Perception(PerceptionConfig(fallback_reader=FallbackReaderConfig("tesseract", ("kor",))), 0.5,
                        depth=FrameDepth("sim"), models=models)
    return plain, hangul


# (font, panel quad in the frame): front-on and near, smaller, at an angle
SIGNS = [("NanumGothic.ttf", frontal_quad(170, 110, 70, 2.4)), ("NanumMyeongjo.ttf", frontal_quad(480, 120, 44, 2.4)),
         ("NanumSquareB.ttf", oblique_quad(330, 340, 90, 66, 190))]


def test_a_hangul_poi_is_found_only_with_the_fallback_reader(perceptions, draw):
    plain, hangul = perceptions
    image = textured_background(480, 640, seed=3)
    drawn = [place(image, *draw("카페", font, 60, PANELS[i % 2]), quad, "카페") for i, (font, quad) in enumerate(SIGNS)]
    frame = Frame(image, INTR, 1.0, plane_depth((8.0, 0.0), 170.0)[0])
    poi = PoiSpec("Cafe", "카페")  # no templates: only its text can match

    without = plain.observe(frame, poi)
    assert not without.found and len(without.boxes) >= len(SIGNS)  # detected, but not read as Hangul
    found = hangul.observe(frame, poi)
    assert found.found and found.match.breakdown["text"] == 1.0, found.reason
    assert found.observation is not None and "read_again" in found.timings_ms
    for sign in drawn:  # every sign, in each font, size and angle, read as what it says
        box = max(found.boxes, key=lambda b: quad_iou(b.quad, sign.text_quad))
        assert quad_iou(box.quad, sign.text_quad) > 0.5 and normalize_text(box.text) == "카페", box.text


def test_latin_signs_keep_the_main_recognisers_reads(perceptions):
    """A Korean reader misreads Latin text, but less confidently: the main recogniser's reads stay."""
    _, hangul = perceptions
    signs = [("PARIS BAGUETTE", frontal_quad(430, 100, 44, 6.5)), ("Cafe Pascucci", oblique_quad(260, 380, 64, 38, 260)),
             ("OLIVE YOUNG", frontal_quad(250, 220, 40, 5.5)), ("GS25", frontal_quad(110, 300, 30, 2.3))]
    image, drawn = street_frame(signs, seed=5)
    frame = Frame(image, INTR, 1.0, plane_depth((10.0, 0.0), 165.0)[0])
    boxes = hangul.observe(frame, PoiSpec("Olive Young", "OLIVE YOUNG")).boxes
    for sign in drawn:
        box = max(boxes, key=lambda b: quad_iou(b.quad, sign.text_quad))
        assert normalize_text(box.text) == normalize_text(sign.text)
