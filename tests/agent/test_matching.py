"""POI matching: text normalisation, distractors rejected, parts of the sign kept as candidates, local features
explain the whole box, the paper's embedding cosine on a tiny real ONNX model. Confusable names: test_confusable_names.
"""

from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from agent.config import AgentConfig
from agent.perception.matching import EmbeddingModel, PoiMatcher, PoiSpec, text_evidence
from agent.perception.measure import text_edge_heights
from agent.perception.models import ModelError, onnx_session
from agent.perception.text_detection import TextBox
from agent.perception.text_normalize import edit_distance, normalize_text, text_similarity
from agent.perception.text_recognition import rectified_crop
from agent.app.eval.scenes import (frontal_quad, oblique_quad, place, sign_panel, street_frame,
                                           textured_background)

# --- text ---------------------------------------------------------------------------------------------------------


def test_normalisation_folds_case_spacing_punctuation_and_lookalikes():
    assert normalize_text("Cafe  Pascucci!") == "CAFEPASCUCCI"
    assert normalize_text("GS25") == normalize_text("G5Z5") == normalize_text("gs25")
    assert normalize_text("ＧＳ２５") == normalize_text("GS25")  # full-width forms
    assert normalize_text("L0TTER1A") == normalize_text("LOTTERIA")
    assert normalize_text("B8") == "BB" and normalize_text("6G") == "GG"
    assert normalize_text("관정 CAFE") == "관정CAFE"  # letters of any script are kept


def test_edit_distance_against_known_values():
    assert edit_distance("KITTEN", "SITTING") == 3
    assert edit_distance("", "ABC") == 3
    assert edit_distance("FLAW", "LAWN") == 2
    assert edit_distance("SAME", "SAME") == 0


def test_text_similarity_values():
    assert text_similarity("PARIS BAGUETTE", "Paris Baguette") == 1.0
    assert text_similarity("CAFE", "Cafe Pascucci") == pytest.approx(1 - 8 / 12)
    assert text_similarity("GS25", "CU") == 0.0
    assert text_similarity("", "CU") == 0.0
    assert text_similarity("PAR1S BA6UETTE", "Paris Baguette") == 1.0  # look-alikes cost nothing
    assert text_similarity("PARIS BAGUETIE", "Paris Baguette") == pytest.approx(1 - 1 / 13)
    assert text_similarity("PARIS CROISSANT", "Paris Baguette") < 0.5


# --- a street of confusable signs -----------------------------------------------------------------------------------

WHITE_ON_BLUE = ((120, 50, 20), (255, 255, 255))
WHITE_ON_GREEN = ((40, 120, 30), (250, 250, 250))
LAYOUT = [("PARIS BAGUETTE", frontal_quad(330, 70, 60, 6.5), WHITE_ON_BLUE),
          ("PARIS CROISSANT", frontal_quad(330, 160, 60, 7.0), WHITE_ON_BLUE),
          ("CAFE PASCUCCI", oblique_quad(250, 400, 80, 56, 380), WHITE_ON_GREEN),
          ("CAFE", frontal_quad(560, 280, 60, 2.4), WHITE_ON_GREEN),
          ("GS25", frontal_quad(90, 280, 60, 2.3), WHITE_ON_GREEN),
          ("CU", frontal_quad(330, 280, 60, 1.5), WHITE_ON_GREEN)]


@pytest.fixture(scope="module")
def street():
    frame, drawn = street_frame([(t, q) for t, q, _ in LAYOUT], seed=9, colors=[c for _, _, c in LAYOUT])
    boxes = []
    for s in drawn:  # boxes as the detector would give them: the ink box with a margin, and the text read
        c, q = s.text_quad.mean(axis=0), s.text_quad
        h = np.linalg.norm(q[3] - q[0])
        w = np.linalg.norm(q[1] - q[0])
        quad = (c + (q - c) * np.array([1 + 0.5 * h / w, 1.5])).astype(np.float32)
        boxes.append(TextBox(quad, 0.9, 1.0, s.text, 0.95))
    return frame, boxes


def _poi(name: str, sign_text: str, colors, text: str | None = None) -> PoiSpec:
    """A POI whose template is its sign drawn front-on; its text as a person would write it."""
    panel, _ = sign_panel(sign_text, color=colors[0], ink=colors[1])
    return PoiSpec(name, text or sign_text.title(), [panel])


def _by_text(matches):
    return {m.text: m for m in matches}


@pytest.mark.parametrize("with_templates", [False, True])
@pytest.mark.parametrize("poi_text, colors, distractors", [
    ("PARIS BAGUETTE", WHITE_ON_BLUE, ["PARIS CROISSANT"]),
    ("CAFE PASCUCCI", WHITE_ON_GREEN, ["CAFE"]),
    ("GS25", WHITE_ON_GREEN, ["CU"]),
])
def test_the_poi_is_accepted_and_its_distractors_rejected(street, with_templates, poi_text, colors, distractors):
    frame, boxes = street
    poi = _poi(poi_text, poi_text, colors) if with_templates else PoiSpec(poi_text, poi_text.title())
    matcher = PoiMatcher(0.5)
    matches = matcher.match(frame, boxes, poi)
    best = matcher.best(matches)
    assert best is not None and best.text == poi_text and best.score >= 0.5
    scores = _by_text(matches)
    for d in distractors:
        assert scores[d].score < 0.5, (d, scores[d].breakdown)
    if with_templates:
        assert best.breakdown["features"] is not None and best.breakdown["features"] > 0.2


@pytest.mark.parametrize("with_templates", [False, True])
def test_a_part_of_the_sign_stays_a_candidate_another_signs_name_does_not(street, with_templates):
    """'CAFE' may be Cafe Pascucci seen from too far: worth a closer look, not an accept. 'PARIS CROISSANT' is
    another sign's whole name: its shared word does not make it a candidate for Paris Baguette."""
    frame, boxes = street
    approach = AgentConfig().approach_min_score
    matcher = PoiMatcher(0.5)
    for poi_text, colors, part, other in (("CAFE PASCUCCI", WHITE_ON_GREEN, "CAFE", "GS25"),
                                          ("PARIS BAGUETTE", WHITE_ON_BLUE, "PARIS", "PARIS CROISSANT")):
        poi = _poi(poi_text, poi_text, colors) if with_templates else PoiSpec(poi_text, poi_text.title())
        matches = matcher.match(frame, boxes + [_part_of(boxes, poi_text, part)], poi)
        parts = [m for m in matches if m.text == part]  # for CAFE also the corner cafe's own sign
        assert parts and all(approach <= m.score < 0.5 for m in parts), [m.breakdown for m in parts]
        assert _by_text(matches)[other].score < approach, _by_text(matches)[other].breakdown


def _part_of(boxes: list[TextBox], text: str, part: str) -> TextBox:
    """The left part of the box reading `text`, as a recogniser reads a sign cut by the image border."""
    box = next(b for b in boxes if b.text == text)
    q, share = box.quad, len(part) / len(text)
    right_top, right_bottom = q[0] + share * (q[1] - q[0]), q[3] + share * (q[2] - q[3])
    return TextBox(np.array([q[0], right_top, right_bottom, q[3]], np.float32), 0.9, 1.0, part, 0.9)


@pytest.mark.parametrize("read, name", [("happy", "happy yoga"), ("yoga", "happy yoga"), ("coffee", "Coffee Bean"),
                                        ("HUG", "Hugh Gimbap"), ("PARIS", "PARIS BAGUETTE")])
def test_a_read_of_one_word_does_not_reach_into_the_next_by_a_letter_they_share(read, name):
    """A read that ends (or starts) on a letter the name's next (or previous) word also has shows its own word
    only, however its letters could be aligned: the other word stays wholly unseen, so the read is a candidate
    worth a closer look, never the whole name."""
    letters = len(name.replace(" ", ""))
    evidence = text_evidence(read, name)
    assert evidence.score == 0.0 and evidence.hint == pytest.approx(len(read) / letters)
    (match,) = PoiMatcher(0.5).match(np.zeros((480, 640, 3), np.uint8),
                                     [TextBox(frontal_quad(320, 240, 30, 4.0), 0.9, 1.0, read, 0.9)],
                                     PoiSpec(name, name))
    assert AgentConfig().approach_min_score <= match.score < 0.5


def test_absent_poi_gives_no_match_but_a_best_candidate(street):
    frame, boxes = street
    poi = PoiSpec("Lotteria", "LOTTERIA")
    matcher = PoiMatcher(0.5)
    matches = matcher.match(frame, [b for b in boxes if b.text != "LOTTERIA"], poi)
    assert matcher.best(matches) is None
    assert matches[0].score == max(m.score for m in matches) < 0.5


def test_features_must_explain_the_whole_box(street):
    """'CAFE' matches the first four letters of a 'Cafe Pascucci' template well, but the template does not map onto
    the CAFE box: low support. The real sign, seen at an angle, is well supported."""
    frame, boxes = street
    poi = _poi("pascucci", "CAFE PASCUCCI", WHITE_ON_GREEN)
    matcher = PoiMatcher(0.5)
    by_text = {b.text: b for b in boxes}
    real = matcher.feature_score(rectified_crop(frame, by_text["CAFE PASCUCCI"].quad), poi)
    part = matcher.feature_score(rectified_crop(frame, by_text["CAFE"].quad), poi)
    other = matcher.feature_score(rectified_crop(frame, by_text["GS25"].quad), poi)
    assert real > 0.3
    assert part < 0.15 and other < 0.05


def test_visual_evidence_is_skipped_when_the_text_rules_the_box_out(street):
    frame, boxes = street
    scores = _by_text(PoiMatcher(0.5).match(frame, boxes, _poi("gs25", "GS25", WHITE_ON_GREEN)))
    assert scores["PARIS BAGUETTE"].breakdown["features"] is None
    assert scores["PARIS BAGUETTE"].breakdown["embedding"] is None
    assert scores["GS25"].breakdown["features"] is not None


def test_a_sign_read_in_pieces_is_matched_as_one_run(street):
    frame, boxes = street
    whole = next(b for b in boxes if b.text == "CAFE PASCUCCI")
    q = whole.quad
    cut = 0.45
    top, bottom = q[0] + cut * (q[1] - q[0]), q[3] + cut * (q[2] - q[3])
    left = TextBox(np.array([q[0], top, bottom, q[3]], np.float32), 0.9, 1.0, "CAFEPA", 0.9)
    right = TextBox(np.array([top, q[1], q[2], bottom], np.float32), 0.9, 1.0, "SCUCCI", 0.9)
    pieces = [b for b in boxes if b is not whole] + [left, right]
    matcher = PoiMatcher(0.5)
    best = matcher.best(matcher.match(frame, pieces, _poi("pascucci", "CAFE PASCUCCI", WHITE_ON_GREEN)))
    assert best is not None and best.text == "CAFEPA SCUCCI" and best.breakdown["text"] == 1.0
    assert np.allclose(best.box.quad, q)


def test_of_two_equal_matches_the_nearer_sign_wins():
    frame, drawn = street_frame([("CU", frontal_quad(150, 200, 40, 1.6)), ("CU", frontal_quad(450, 200, 80, 1.6))],
                                seed=1)
    boxes = [TextBox(frontal_quad(*s.text_quad.mean(axis=0), np.linalg.norm(s.text_quad[3] - s.text_quad[0]) * 1.5,
                                  1.5), 0.9, 1.0, "CU", 0.9) for s in drawn]
    matches = PoiMatcher(0.5).match(frame, boxes, PoiSpec("CU", "CU"))
    assert matches[0].score == matches[1].score == 1.0
    assert matches[0].box is boxes[1]


def test_poi_spec_refuses_bad_input():
    with pytest.raises(ValueError, match="empty"):
        PoiSpec("x", "  ")
    with pytest.raises(ValueError, match="template 0"):
        PoiSpec("x", "X", [np.zeros((20, 20), np.float32)])


def test_template_proportion_turns_text_height_into_sign_height():
    """The template (the sign front-on) gives sign height / text height; times the text height measured in a frame
    where the same sign is 70 px tall, that is 70 px."""
    panel, ink_box = sign_panel("LOTTERIA", text_height_px=22)
    matcher = PoiMatcher(0.5, find_text=lambda img: [TextBox(_margin(ink_box, 4), 0.9, 1.0)])
    poi = PoiSpec("lotteria", "LOTTERIA", [panel])
    ratio = matcher.sign_to_text(poi)
    assert ratio == pytest.approx(panel.shape[0] / (ink_box[3, 1] - ink_box[0, 1]), rel=0.15)
    frame = textured_background(480, 640, seed=5)
    sign = place(frame, panel, ink_box, frontal_quad(320, 240, 70, panel.shape[1] / panel.shape[0]), "LOTTERIA")
    left, right = text_edge_heights(frame, _margin(sign.text_quad, 4))
    assert ratio * (left + right) / 2 == pytest.approx(70, rel=0.04)
    assert PoiMatcher(0.5).sign_to_text(poi) is None  # without a text finder: unknown


def _margin(q: np.ndarray, px: float) -> np.ndarray:
    return (q + np.array([[-px, -px], [px, -px], [px, px], [-px, px]])).astype(np.float32)


# --- the paper's embedding matcher on tiny ONNX models ---------------------------------------------------------------

def _mean_colour_model(path, batch="n", rank4=True):
    """Features = per-channel mean of the (ImageNet-normalised) input: cosine similarity is then a known function
    of the two images' mean colours."""
    shape = [batch, 3, 224, 224] if rank4 else [batch, 3 * 224 * 224]
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, shape)
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [batch, 3])
    node = helper.make_node("ReduceMean", ["x"], ["y"], axes=[2, 3], keepdims=0)
    model = helper.make_model(helper.make_graph([node], "g", [x], [y]), opset_imports=[helper.make_opsetid("", 13)])
    onnx.save(model, str(path))
    return path


def _normalised_rgb(bgr) -> np.ndarray:
    rgb = np.array(bgr[::-1], float) / 255.0
    return (rgb - [0.485, 0.456, 0.406]) / [0.229, 0.224, 0.225]


@pytest.mark.parametrize("batch", ["n", 1])
def test_embedding_cosine_of_uniform_images(tmp_path, batch):
    emb = EmbeddingModel(onnx_session(_mean_colour_model(tmp_path / "e.onnx", batch), "embedding model"))
    a, b = (200, 40, 30), (180, 90, 60)
    feats = emb.embed([np.full((50, 120, 3), a, np.uint8), np.full((30, 30, 3), b, np.uint8)])
    va, vb = _normalised_rgb(a), _normalised_rgb(b)
    assert feats[0] == pytest.approx(va / np.linalg.norm(va), abs=1e-4)
    assert float(feats[0] @ feats[1]) == pytest.approx(va @ vb / np.linalg.norm(va) / np.linalg.norm(vb), abs=1e-4)


def test_embedding_joins_the_fused_score(tmp_path):
    emb = EmbeddingModel(onnx_session(_mean_colour_model(tmp_path / "e.onnx"), "embedding model"))
    template_colour, sign_colour = (30, 60, 200), (40, 70, 190)
    image = np.full((200, 300, 3), sign_colour, np.uint8)
    box = TextBox(frontal_quad(150, 100, 60, 3), 0.9, 1.0, "LOTTERIA", 0.9)
    poi = PoiSpec("lotteria", "LOTTERIA", [np.full((60, 180, 3), template_colour, np.uint8)])
    (m,) = PoiMatcher(0.5, emb).match(image, [box], poi)
    va, vb = _normalised_rgb(template_colour), _normalised_rgb(sign_colour)
    cosine = va @ vb / np.linalg.norm(va) / np.linalg.norm(vb)
    assert m.breakdown["embedding"] == pytest.approx(max(0.0, cosine), abs=1e-4)
    assert m.breakdown["features"] == 0.0  # a uniform image has no features
    assert m.score == pytest.approx((0.6 * 1.0 + 0.4 * 0.0 + 0.4 * m.breakdown["embedding"]) / 1.4)


def test_embedding_model_with_a_wrong_input_is_refused(tmp_path):
    session = onnx_session(_mean_colour_model_flat(tmp_path / "flat.onnx"), "embedding model")
    with pytest.raises(ModelError, match="expected N x 3 x 224 x 224"):
        EmbeddingModel(session)


def _mean_colour_model_flat(path):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["n", 12])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["n", 12])
    model = helper.make_model(helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y]),
                              opset_imports=[helper.make_opsetid("", 13)])
    onnx.save(model, str(path))
    return path


def test_no_embedding_model_no_paper_score():
    with pytest.raises(ValueError, match="embedding_model"):
        PoiMatcher(0.5).embedding_score(np.zeros((10, 10, 3), np.uint8), PoiSpec("x", "X"))
