"""CTC text recognition: reads drawn signs (front-on and at an angle), batching is transparent, decoding rules."""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from agent.perception.models import ModelError, ensure_models, onnx_session
from agent.perception.text_detection import TextBox
from agent.perception.text_normalize import normalize_text
from agent.perception.text_recognition import TextRecognizer, rectified_crop, width_batches
from agent.app.eval.scenes import frontal_quad, oblique_quad, street_frame


@pytest.fixture(scope="session")
def recognizer():
    return TextRecognizer(onnx_session(ensure_models()["rec"], "text recognition model"))


def _grown(quad: np.ndarray, by: float = 0.25) -> np.ndarray:
    """The ink box grown about its centre by `by` of its height on every side (what a detector would give)."""
    c = quad.mean(axis=0)
    h = np.linalg.norm(quad[3] - quad[0])
    w = np.linalg.norm(quad[1] - quad[0])
    return (c + (quad - c) * np.array([1 + 2 * by * h / w, 1 + 2 * by])).astype(np.float32)


SIGNS = [("PARIS BAGUETTE", frontal_quad(320, 80, 44, 6.5)), ("GS25", frontal_quad(520, 250, 44, 2.5)),
         ("Cafe Pascucci", oblique_quad(260, 380, 64, 38, 260)), ("LOTTE TOUR", oblique_quad(150, 250, 34, 50, 190)),
         ("CU", frontal_quad(400, 250, 40, 1.6))]


def test_reads_signs_front_on_and_at_an_angle(recognizer):
    frame, drawn = street_frame(SIGNS, seed=7)
    boxes = [TextBox(_grown(s.text_quad), 0.9, 1.0) for s in drawn]
    read = recognizer.recognize(frame, boxes)
    for box, sign in zip(read, drawn):
        assert normalize_text(box.text) == normalize_text(sign.text)
        assert 0.6 < box.text_score <= 1.0
        assert box.quad is boxes[drawn.index(sign)].quad  # only text and score are added


def test_batching_does_not_change_what_is_read(recognizer):
    frame, drawn = street_frame(SIGNS, seed=8)
    boxes = [TextBox(_grown(s.text_quad), 0.9, 1.0) for s in drawn]
    one_by_one = TextRecognizer(recognizer.session, batch_size=1).recognize(frame, boxes)
    batched = TextRecognizer(recognizer.session, batch_size=8).recognize(frame, boxes)
    # padding may tip a letter's case (u / U) but not what the sign says
    assert [normalize_text(b.text) for b in one_by_one] == [normalize_text(b.text) for b in batched]
    assert np.allclose([b.text_score for b in one_by_one], [b.text_score for b in batched], atol=0.15)


def test_nothing_to_read_is_empty_with_zero_score(recognizer):
    flat = np.full((100, 300, 3), 128, np.uint8)
    (box,) = recognizer.recognize(flat, [TextBox(frontal_quad(150, 50, 40, 5), 0.9, 1.0)])
    assert box.text == "" and box.text_score == 0.0
    assert recognizer.recognize(flat, []) == []


def test_character_set_comes_from_the_model_metadata(recognizer):
    assert recognizer.characters[0] == "<blank>" and recognizer.characters[-1] == " "
    assert {"A", "Z", "0", "9"} <= set(recognizer.characters)
    assert len(recognizer.characters) == recognizer.session.get_outputs()[0].shape[2]


# --- decoding and helpers, on a tiny model whose metadata is known ------------------------------------------------

def _tiny_rec_model(path, characters: str | None):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n", 3, 48, "w"])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["n", 3, 48, "w"])
    model = helper.make_model(helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y]),
                              opset_imports=[helper.make_opsetid("", 13)])
    if characters is not None:
        helper.set_model_props(model, {"character": characters})
    onnx.save(model, str(path))
    return onnx_session(path, "text recognition model")


def test_greedy_ctc_decoding(tmp_path):
    rec = TextRecognizer(_tiny_rec_model(tmp_path / "r.onnx", "A\nB\nC"))
    assert rec.characters == ["<blank>", "A", "B", "C", " "]
    best = [1, 1, 0, 1, 2, 2, 4, 3, 0]   # A A _ A B B ' ' C _  ->  "AAB C"
    peak = [0.9, 0.5, 0.8, 0.7, 0.6, 0.2, 0.95, 0.4, 0.99]
    probs = np.full((len(best), 5), 0.01, np.float32)
    probs[np.arange(len(best)), best] = peak
    text, score = rec.decode(probs)
    assert text == "AAB C"
    assert score == pytest.approx(np.mean([0.9, 0.7, 0.6, 0.95, 0.4]))  # the first step of each kept run
    assert rec.decode(np.eye(5, dtype=np.float32)[[0, 0, 0]]) == ("", 0.0)


def test_model_and_metadata_that_disagree_are_refused(tmp_path):
    rec = TextRecognizer(_tiny_rec_model(tmp_path / "r.onnx", "A\nB"))
    probs = np.zeros((3, 7), np.float32)
    probs[:, 6] = 1.0  # class 6 does not exist in a 2-character set
    with pytest.raises(ModelError, match="character set"):
        rec.decode(probs)


def test_model_without_character_metadata_is_refused(tmp_path):
    with pytest.raises(ModelError, match="'character'"):
        TextRecognizer(_tiny_rec_model(tmp_path / "r.onnx", None))


def test_width_batches_group_similar_widths():
    # sorted: 50, 100, 105, 300, 310; padding 100 -> 105 is small, 105 -> 300 is not
    assert width_batches([100, 300, 105, 310, 50], 8) == [[4], [0, 2], [1, 3]]
    assert width_batches([100] * 5, 2) == [[0, 1], [2, 3], [4]]
    assert width_batches([], 4) == []


def test_rectified_crop_of_an_axis_aligned_box_is_the_slice():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (120, 200, 3), dtype=np.uint8)
    quad = np.array([[10, 20], [110, 20], [110, 60], [10, 60]], np.float32)
    crop = rectified_crop(img, quad)
    assert crop.shape == (40, 100, 3)
    assert np.array_equal(crop, img[20:60, 10:110])
