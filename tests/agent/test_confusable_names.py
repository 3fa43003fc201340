"""A sign is its whole name: other signs that share a word with the POI, short codes one character apart and names
that fold to the same look-alikes are not accepted; true reads are, noisy and partial ones included (the misreads a
real recogniser makes: dropped letters, I/1, O/0, S/5, B/8, merged and split words, lower case); a part of the name
is a candidate worth a closer look, not an accept. Labels are by construction (which sign was read), independent of
the scorer."""

from __future__ import annotations

import numpy as np
import pytest

from agent.config import AgentConfig
from agent.perception.matching import PoiMatcher, PoiSpec, SignVocabulary, text_evidence
from agent.perception.text_detection import TextBox
from agent.app.eval.scenes import frontal_quad, oblique_quad, sign_panel, street_frame

ACCEPT = AgentConfig().accept_score
APPROACH = AgentConfig().approach_min_score

# (what was read: another sign's text, the POI's name)
CONFUSABLE = [
    # another sign sharing a word with the POI (the first four are false accepts seen on real photographs)
    ("NO PARKING", "DOUBLE PARKING"), ("copy centre", "Sports Centre"), ("NOTICE", "NO LITTER"),
    ("PARIS CROISSANT", "PARIS BAGUETTE"), ("GIMBAP HEAVEN", "HUGH GIMBAP"), ("FANCY NAILS", "FRANGCORS FANCY"),
    ("LOTTE MART", "LOTTE TOUR"), ("CITY BOOKS", "BOOKS"), ("BOOKS", "CITY BOOKS"), ("STAFF PARKING", "PARKING"),
    ("PARKING", "NO PARKING"), ("CAFE PASCUCCI", "CAFE"), ("SUSHI BAR", "SUSHI KING"), ("CITY HALL", "CITY BANK"),
    ("PARK HOTEL", "PARK PLAZA"), ("SEOUL BAKERY", "PARIS BAKERY"), ("NO SMOKING", "NO PARKING"),
    ("STARBUCKS COFFEE", "STAR COFFEE"), ("GRAND HOTEL", "GRAND PLAZA"), ("PUSH", "PULL"),
    ("KING BURGER", "BURGER KING"), ("EXIT", "EXIT 3"), ("GATE", "GATE 12"),
    # the second street's distractors: lettering with a POI's words in its font and colours, or a look-alike name
    ("les jours", "tous les jours"), ("HOTEL", "Grand Hotel"), ("coffee", "Coffee Bean"), ("MARKET", "Flower Market"),
    ("Optical", "Optika"), ("Good Morning", "Morning Bakery"),
    # short codes one or two characters apart
    ("GM125", "GS25"), ("GS26", "GS25"), ("CS25", "GS25"), ("EMART24", "GS25"), ("GU", "CU"), ("KEC", "KFC"),
    ("A21", "A12"), ("GATE 13", "GATE 12"), ("B2", "B1"),
    # names the old folding made equal (L with I, G with 6) where the recogniser does not confuse them
    ("ILLY", "LILY"), ("B16", "BIG"), ("6525", "GS25"),
]

# (what was read of the POI's sign, the POI's name as a person would type it). The reads marked "rendered" are
# the recogniser's own, of the first street's rendered frames (agent.app.eval.perception_eval).
TRUE = [
    ("PARIS BAGUETTE", "Paris Baguette"), ("PARISBAGUETTE", "Paris Baguette"), ("PAR1S BAGUETTE", "Paris Baguette"),
    ("PARIS BAGUETIE", "Paris Baguette"), ("paris baguette", "Paris Baguette"), ("PARIS BA UETTE", "Paris Baguette"),
    ("CAFEPA SCUCCI", "Cafe Pascucci"), ("CAFE PA5CUCC1", "Cafe Pascucci"), ("PASCUCCI", "Cafe Pascucci"),
    ("L0TTERIA", "Lotteria"), ("LOTTERA", "Lotteria"), ("lotteria", "Lotteria"), ("FRANGCORSFANC", "Frangcors Fancy"),
    ("L0TTE T0UR", "Lotte Tour"), ("GS25", "GS25"), ("G525", "GS25"), ("GS 25", "GS25"), ("gs2s", "GS25"),
    ("cu", "CU"), ("C U", "CU"), ("7-ELEVEN", "7 ELEVEN"), ("7ELEVFN", "7 ELEVEN"), ("E-MART 24", "EMART24"),
    ("8OOKS", "BOOKS"), ("CITY B00KS", "CITY BOOKS"), ("CITYBOOKS", "City Books"), ("SP0RTS CENTRE", "Sports Centre"),
    ("DOUBLE PARKlNG", "DOUBLE PARKING"), ("NO PARK1NG", "NO PARKING"), ("N0TICE", "NOTICE"),
    # rendered: a misread letter, an inserted one, letters dropped where the sign left the view or blurred
    ("HUE GIMBA", "Hugh Gimbap"), ("HUGHGINBAP", "Hugh Gimbap"), ("HUGH MBAP", "Hugh Gimbap"),
    ("LOITTERIA", "Lotteria"), ("LITTERIA", "Lotteria"), ("CAPEPASCCI", "Cafe Pascucci"),
    ("EPASCUCCI", "Cafe Pascucci"), ("RANGCORSFANCY", "Frangcors Fancy"), ("RISB UETTE", "Paris Baguette"),
]

# (a part of the POI's sign that was read, the POI's name): worth a closer look, not the sign yet
PARTS = [("CAFE", "Cafe Pascucci"), ("HUGH", "Hugh Gimbap"), ("GS2", "GS25"), ("U", "CU"), ("PARKING", "NO PARKING"),
         ("EXIT", "EXIT 3"), ("LOT", "Lotteria"), ("BOOKS", "CITY BOOKS")]

KNOWN = sorted({name for _, name in CONFUSABLE + TRUE + PARTS})


def _box(text: str) -> TextBox:
    return TextBox(frontal_quad(320, 240, 40, 4.0), 0.9, 1.0, text, 0.9)


def _text_only_score(read: str, name: str, known: list[str]) -> float:
    """The fused score of a box reading `read` for a POI without templates: text is all the evidence."""
    (match,) = PoiMatcher(ACCEPT, known_names=known).match(np.zeros((480, 640, 3), np.uint8), [_box(read)],
                                                            PoiSpec(name, name))
    return match.score


@pytest.mark.parametrize("known", [[], KNOWN], ids=["alone", "among known names"])
@pytest.mark.parametrize("read, name", CONFUSABLE)
def test_another_signs_name_is_not_accepted(read, name, known):
    assert _text_only_score(read, name, known) < ACCEPT


@pytest.mark.parametrize("known", [[], KNOWN], ids=["alone", "among known names"])
@pytest.mark.parametrize("read, name", TRUE)
def test_a_true_read_is_accepted(read, name, known):
    assert _text_only_score(read, name, known) >= ACCEPT


@pytest.mark.parametrize("read, name", PARTS)
def test_a_part_of_the_name_is_a_candidate_not_an_accept(read, name):
    assert APPROACH <= _text_only_score(read, name, KNOWN) < ACCEPT


@pytest.mark.parametrize("read, name, side", [("BAGUETTE", "Paris Baguette", "start"), ("LOTTE", "Lotte Tour", "end"),
                                              ("les jours", "tous les jours", "start")])
def test_a_word_is_missing_only_where_the_sign_may_leave_the_image(read, name, side):
    """A read missing a whole word of the name is the name cut by the image border when its box reaches the border
    on that side; anywhere else it is a sign of its own, only worth a closer look."""
    def score(x0: float) -> float:
        box = TextBox(frontal_quad(x0 + 80, 240, 30, 160 / 30), 0.9, 1.0, read, 0.9)
        (m,) = PoiMatcher(ACCEPT).match(np.zeros((480, 640, 3), np.uint8), [box], PoiSpec(name, name))
        return m.score

    at_border, opposite = (0.0, 480.0) if side == "start" else (480.0, 0.0)
    assert score(at_border) >= ACCEPT
    assert APPROACH <= score(opposite) < ACCEPT and APPROACH <= score(240.0) < ACCEPT


def test_the_test_sets_are_large_enough():
    assert len(CONFUSABLE) >= 30 and len(TRUE) >= 30


def test_a_word_other_known_names_share_weighs_less():
    """'LOTTE' tells Lotte Tour from the rest only while no other known sign says LOTTE; a common sign word ('CAFE')
    shows less of 'Cafe Pascucci' than its own word does."""
    alone = SignVocabulary(["LOTTE TOUR"])
    shared = SignVocabulary(["LOTTE TOUR", "LOTTE MART", "LOTTE WORLD"])
    assert text_evidence("LOTTE", "LOTTE TOUR", shared).coverage < text_evidence("LOTTE", "LOTTE TOUR", alone).coverage
    assert alone.weight("LOTTE") == 1.0 and shared.weight("LOTTE") == pytest.approx(1 / 3)
    assert text_evidence("CAFE", "CAFE PASCUCCI").coverage < 4 / 12 < 8 / 12 < text_evidence(
        "PASCUCCI", "CAFE PASCUCCI").coverage
    # a letter share the old edit distance gave: whatever the weights, the hint stays the read's share of letters
    assert text_evidence("CAFE", "CAFE PASCUCCI").hint == pytest.approx(4 / 12)


def test_foreign_text_lowers_the_score_and_the_hint():
    """The read's own content that the name does not explain: none for a partial read, all of 'HEAVEN' here."""
    partial, other = text_evidence("GIMBAP", "HUGH GIMBAP"), text_evidence("GIMBAP HEAVEN", "HUGH GIMBAP")
    assert partial.foreign == 0.0 and other.foreign == pytest.approx(6 / 12)
    assert other.score < 0.05 and other.hint < 0.05 < APPROACH <= partial.hint


# --- read by the real recogniser ---------------------------------------------------------------------------------

PAIRS_DRAWN = [("DOUBLE PARKING", "NO PARKING"), ("SPORTS CENTRE", "COPY CENTRE"), ("GS25", "GM125"),
               ("NO LITTER", "NOTICE"), ("CITY BOOKS", "BOOKS")]


@pytest.fixture(scope="module")
def perception():
    from agent.config import PerceptionConfig
    from agent.perception.depth import FrameDepth
    from agent.perception.models import ensure_models
    from agent.perception.pipeline import Perception

    return Perception(PerceptionConfig(), ACCEPT, depth=FrameDepth("sim"), models=ensure_models())


@pytest.mark.parametrize("height_px, oblique, case", [(22, True, str.upper), (30, False, str.lower)])
def test_drawn_confusable_signs_are_told_apart(perception, height_px, oblique, case):
    """Each POI of a pair and its confusable partner drawn side by side, read by the real detector and recogniser:
    the POI is found on its own sign (with and without a template) and its partner is never accepted for it."""
    signs = []
    for row, (poi, other) in enumerate(PAIRS_DRAWN):
        cy = 50 + row * 90
        for cx, text in ((170, poi), (470, other)):
            aspect = 0.62 * len(text) + 0.8
            quad = (oblique_quad(cx, cy, height_px, height_px * 0.75, height_px * aspect) if oblique
                    else frontal_quad(cx, cy, height_px, aspect))
            signs.append((case(text), quad))
    image, drawn = street_frame(signs, seed=3)
    boxes = perception.recognizer.recognize(image, perception.detector.detect(image, (1.0,)))
    matcher = PoiMatcher(ACCEPT, find_text=lambda template: [])  # the whole template is its text
    for k, (poi, other) in enumerate(PAIRS_DRAWN):
        own, partner = drawn[2 * k], drawn[2 * k + 1]
        for spec in (PoiSpec(poi, poi.title()), PoiSpec(poi, poi.title(), [sign_panel(case(poi))[0]])):
            matches = matcher.match(image, boxes, spec)
            best = matcher.best(matches)
            assert best is not None and _inside(best.box.center, own.quad), (poi, [(m.text, m.score) for m in matches])
            on_partner = [m for m in matches if _inside(m.box.center, partner.quad)]
            assert on_partner and all(m.score < ACCEPT for m in on_partner), [(m.text, m.score) for m in on_partner]


def _inside(point, quad: np.ndarray) -> bool:
    x, y = point
    (x0, y0), (x1, y1) = quad.min(axis=0), quad.max(axis=0)
    return x0 <= x <= x1 and y0 <= y <= y1
