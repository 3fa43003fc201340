"""POI matching: which detected text box, if any, is the sign we are looking for.

Three kinds of evidence, each a score in [0, 1]:
- text: whether the recognised text is the POI's whole name (`text_evidence`). The read and the name are aligned
  letter by letter (spaces ignored, so merged and split words align; look-alikes the recogniser confuses cost
  nothing). Two shares come out: how much of the name the read shows, each word weighted by how distinctive it is
  (inverse document frequency over the known sign names and a list of common sign words), and how much of the read
  the name does not explain. The score is the first times a consistency that falls fast with the second: a partial
  or noisy read of the name keeps its share, another sign that shares a word or most letters ("NO PARKING" for
  "DOUBLE PARKING", "GM125" for "GS25") does not. Nor does a read that lacks a code of the name or, away from the
  image border, a distinctive word at its start or end ("HOTEL" lettering beside "Grand Hotel");
- features: local-feature matching (SIFT, Lowe's ratio test, RANSAC homography) of the box's rectified crop
  against the POI's template images. A match counts only as far as it explains the whole box: the score is the
  RANSAC inlier share times the overlap (IoU) of the template's text region, mapped through the homography, with
  the crop. So "CAFE" does not pass as "Cafe Pascucci" just because its four letters match well;
- embedding (the paper's method, when an embedding model is configured): crop and templates resized to 224 x 224,
  ImageNet-normalised, cosine similarity of the model's output features, best template.
The fused score is the weighted mean of the available ones; a box is the POI when its fused score reaches the
acceptance threshold (the paper's 0.5). Below it the score ranks candidates worth a closer look: there the text part
is the larger of the text score and the read's share of the name's letters, whatever their weight ("CAFE" far off
may be "Cafe Pascucci" seen from too far), kept under the threshold. Visual evidence is computed only for boxes
whose text leaves the threshold reachable, so a street full of unrelated signs costs little.
"""

from __future__ import annotations

import math
import re
import unicodedata
import weakref
from collections import Counter
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Callable, Iterable

import cv2
import numpy as np
import onnxruntime as ort

from agent.perception.measure import sign_to_text_ratio
from agent.perception.models import ModelError
from agent.perception.text_detection import TextBox, line_runs, quad_iou
from agent.perception.text_normalize import canonical_text
from agent.perception.text_recognition import rectified_crop

# Kept from the edit-distance score: with the whole-name text score they accept 413 (was 414) of 626 reads of POI
# signs, far and partial ones included, in 700 rendered views of both streets (7 lost, partial reads that now stay
# candidates; 6 gained), and 2 (was 18) of 7805 reads of other signs.
WEIGHTS = {"text": 0.6, "features": 0.4, "embedding": 0.4}
EMBED_SIZE = 224
IMAGENET_MEAN_RGB = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD_RGB = np.array([0.229, 0.224, 0.225], np.float32)
FEATURE_HEIGHT_PX = 64   # crops and templates are compared at this height
RATIO_TEST = 0.8
MIN_GOOD_MATCHES = 8     # fewer cannot support a homography estimate worth trusting
FULL_INLIERS = 16        # this many RANSAC inliers count as full support
RANSAC_REPROJ_PX = 4.0

# Words on many signs whatever the place is called: what a place is, where it is, what a notice says. Each counts as
# if COMMON_WORD_SIGNS other known signs carried it, so it weighs less than a name's own words.
COMMON_SIGN_WORDS = frozenset("""
    CAFE COFFEE BAKERY BAR PUB RESTAURANT GRILL KITCHEN PIZZA CHICKEN BURGER FOOD TEA HOTEL MOTEL INN HOSTEL
    SHOP STORE MART MARKET SUPERMARKET PHARMACY BANK BOOK BOOKS SALON HAIR NAILS BEAUTY CLINIC DENTAL HOSPITAL
    OPTICAL GYM FITNESS STUDIO GALLERY CINEMA THEATRE THEATER LIBRARY MUSEUM SCHOOL ACADEMY CHURCH OFFICE POST
    STATION CENTRE CENTER PLAZA MALL HALL HOUSE STREET ST ROAD RD AVENUE
    NO PARKING ENTRANCE ENTRY EXIT OPEN CLOSED TOILET TOILETS WC NOTICE WARNING DANGER CAUTION STOP ONLY PRIVATE
    KEEP OUT SMOKING LITTER PUSH PULL THE AND OF AT IN ON FOR CO LTD INC""".split())
COMMON_WORD_SIGNS = 2
# Letter/digit pairs the recogniser reads for one another: measured with PP-OCRv4 rec on 2500 random letter/digit
# strings drawn 6-10 px tall in four Hershey fonts, blurred and squeezed (as far and oblique signs are), each pair
# read as the other in >= 10 % of its occurrences in one direction (L/1: lower-case l); and G/9, lower-case "gs25"
# read "9s25". Reading one for the other costs nothing. Not look-alikes there: G/6 (< 1 %) and L/I (~5 %, and
# only across case), unlike the folding of text_normalize.
LOOKALIKE_PAIRS = frozenset(map(frozenset, ("O0", "OQ", "0Q", "I1", "L1", "S5", "B8", "Z2", "G9")))
# the share of a read the name does not explain at which its consistency falls to 1/e: 90 % of the reads of
# rendered POI signs have under 0.07 (consistency > 0.92), three quarters of test_confusable_names' other names over
# 0.15 (< 0.70)
FOREIGN_TOLERANCE = 0.25
CODE_MAX_LETTERS = 3      # a word this short is a code ("CU", "KFC"): one misread letter makes another code
HINT_CEILING = 0.9        # a candidate ranked by its letter share scores at most this share of the threshold


@dataclass(eq=False)
class PoiSpec:
    """What the POI is: its name, the text on its sign, template images of the sign (BGR), its sign height."""

    name: str
    text: str
    templates: list[np.ndarray] = field(default_factory=list)
    sign_height_m: float | None = None

    def __post_init__(self) -> None:
        if not self.text.strip():
            raise ValueError(f"POI {self.name!r}: its sign text is empty")
        for i, t in enumerate(self.templates):
            if not (isinstance(t, np.ndarray) and t.dtype == np.uint8 and t.ndim == 3 and t.shape[2] == 3
                    and min(t.shape[:2]) >= 8):
                raise ValueError(f"POI {self.name!r}: template {i} is not a BGR uint8 image of at least 8 x 8 px")


@dataclass(frozen=True)
class PoiMatch:
    """One candidate box scored against the POI. `breakdown` has each evidence's score, None when not used."""

    box: TextBox
    text: str
    score: float
    breakdown: dict[str, float | None]


def words(text: str) -> list[str]:
    """The words of a text (split at anything but letters and digits), each canonical: upper case, NFKC."""
    return [w for w in map(canonical_text, re.split(r"[\W_]+", unicodedata.normalize("NFKC", text))) if w]


class SignVocabulary:
    """How distinctive each word of a sign is: 1 / the number of known sign names carrying it (the configured POIs'
    names, plus COMMON_WORD_SIGNS for a common sign word), 1 for a word no known name has."""

    def __init__(self, names: Iterable[str] = ()) -> None:
        self.names = frozenset(names)
        self.signs = Counter(w for name in self.names for w in set(words(name)))

    def including(self, name: str) -> "SignVocabulary":
        """This vocabulary with `name` among the known names (itself when it is already)."""
        return self if name in self.names else SignVocabulary(self.names | {name})

    def weight(self, word: str) -> float:
        return 1.0 / max(1, self.signs[word] + (COMMON_WORD_SIGNS if word in COMMON_SIGN_WORDS else 0))

    def __eq__(self, other: object) -> bool:  # by the names, so evidence computed once is found again
        return isinstance(other, SignVocabulary) and other.names == self.names

    def __hash__(self) -> int:
        return hash(self.names)


@dataclass(frozen=True)
class TextEvidence:
    """How a read compares with a sign's name. coverage: the share of the name's weight the read shows; foreign:
    the share of the read the name does not explain; score: whether the read is the name, coverage x consistency,
    0 while a code of the name is not read whole; hint: how much of the sign the read may show, its share of the
    name's letters (unweighted, codes in part too) x consistency."""

    coverage: float
    foreign: float
    score: float
    hint: float


@lru_cache(maxsize=8192)  # a street's signs are read alike frame after frame
def text_evidence(read: str, name: str, vocabulary: SignVocabulary | None = None, *, cut_start: bool = False,
                  cut_end: bool = False) -> TextEvidence:
    """`read` against the sign `name`, word weights from `vocabulary` (the name's own words otherwise). Each aligned
    pair of characters shows the name by its credit (`_credit`); a read character aligned to none is foreign, a
    name character aligned to none is unseen (a sign partly out of view, or too small to read in full).
    Not the name, whatever the rest (score 0, the hint stands): a code of the name (a word with a digit, or of at
    most CODE_MAX_LETTERS) not read whole, as "GS2" may be GS24; a distinctive word (not a common sign word) wholly
    unseen before the read, or after it, unless the read may be cut there (`cut_start`, `cut_end`: its box reaches
    the image border), as "les jours" lettering is not "tous les jours" cut short."""
    vocabulary = (vocabulary or SignVocabulary()).including(name)
    name_words, read_words = words(name), words(read)
    a, b = "".join(name_words), "".join(read_words)
    if not a or not b:
        return TextEvidence(0.0, 1.0 if b else 0.0, 0.0, 0.0)
    wa = [vocabulary.weight(w) for w in name_words for _ in w]
    wb = [vocabulary.weight(w) for w in read_words for _ in w]
    credits, paired, read_credits = [0.0] * len(a), [False] * len(a), [0.0] * len(b)
    pairs, foreign = [], 0.0
    misread = False  # a misread letter since the last one read right: a second in a row is another word, not noise
    for i, j in _alignment(a, b):
        if i is None:
            foreign += 1.0
        elif j is not None:
            credit = _credit(a[i], b[j])
            credits[i] = read_credits[j] = 0.0 if misread and credit < 1.0 else credit
            paired[i], misread = True, credit < 1.0
            pairs.append((i, j))
            foreign += 1.0 - credits[i]
    # a common word of the read shows no more of a distinctive word it happens to align with ("NO" with DOUBLE's O)
    # than it weighs, unless every letter of it is the name's ("and" of Grand)
    fragment = [min(read_credits[s:e]) == 1.0 for (s, e) in _spans(read_words) for _ in range(s, e)]
    shown_weight = sum(credits[i] * (wa[i] if fragment[j] else min(wa[i], wb[j])) for i, j in pairs)
    spans = _spans(name_words)
    codes_whole = all(min(credits[s:e]) == 1.0 for (s, e), w in zip(spans, name_words) if _is_code(w))
    seen = [i for i, p in enumerate(paired) if p]
    first, last = (seen[0], seen[-1]) if seen else (len(a), -1)
    missing = [w for (s, e), w in zip(spans, name_words) if w not in COMMON_SIGN_WORDS
               and (e <= first and not cut_start or s > last and not cut_end)]
    coverage, foreign_share, shown = shown_weight / sum(wa), foreign / len(b), sum(credits)
    consistency = math.exp(-(foreign_share / FOREIGN_TOLERANCE) ** 2)
    # 1 - the unseen share, in the edit-distance score's own arithmetic: a third of a name's letters then fuses to
    # 0.2 exactly, the agent's default worth a closer look, where 4/12 would round below it
    hint = (1.0 - (len(a) - shown) / len(a)) * consistency
    return TextEvidence(coverage, foreign_share, coverage * consistency if codes_whole and not missing else 0.0, hint)


def _spans(words: list[str]) -> list[tuple[int, int]]:
    """Where each word lies in the words joined: (start, end) character indices."""
    ends = np.cumsum([len(w) for w in words])
    return [(int(e) - len(w), int(e)) for e, w in zip(ends, words)]


def _is_code(word: str) -> bool:
    return len(word) <= CODE_MAX_LETTERS or any(c.isdigit() for c in word)


@lru_cache(maxsize=None)
def _credit(x: str, y: str) -> float:
    """How much reading `y` where the name has `x` shows the name: all of it for the same character or a
    look-alike; half for another letter (a letter stood there, misread); nothing for another digit (a code's digits
    are what tells it from the next code)."""
    if x == y or frozenset((x, y)) in LOOKALIKE_PAIRS:
        return 1.0
    return 0.0 if x.isdigit() or y.isdigit() else 0.5


def _alignment(a: str, b: str) -> tuple[tuple[int | None, int | None], ...]:
    """A least-cost alignment of `a` (the name) and `b` (the read): (i, j) pairs, i or j None where a character
    has no counterpart. Costs: 1 to leave a character unpaired, 2 x (1 - credit) to pair two (0, 1 or 2). Of the
    alignment that pairs the read's characters as late as it can and the one that pairs them as early, the one
    leaving the name's unseen characters in fewer runs: a letter the read ends on may also start the next word of
    the name ("happy" is HAPPY of "happy yoga" with YOGA unseen, not HAPP and the Y of YOGA)."""
    late = _least_cost_alignment(a, b)
    early = tuple((None if i is None else len(a) - 1 - i, None if j is None else len(b) - 1 - j)
                  for i, j in reversed(_least_cost_alignment(a[::-1], b[::-1])))
    return min((late, early), key=_unseen_runs)


def _unseen_runs(alignment: tuple[tuple[int | None, int | None], ...]) -> int:
    """How many runs of consecutive name characters an alignment leaves unpaired."""
    unseen = [j is None for i, j in alignment if i is not None]
    return sum(u and (k == 0 or not unseen[k - 1]) for k, u in enumerate(unseen))


def _least_cost_alignment(a: str, b: str) -> tuple[tuple[int | None, int | None], ...]:
    """A least-cost alignment (see `_alignment`), pairing `b`'s characters as late as it can among equal costs."""
    pair_cost = [[round(2 * (1 - _credit(x, y))) for y in b] for x in a]
    cost = [list(range(len(b) + 1))]
    for i, row_cost in enumerate(pair_cost, 1):  # Levenshtein's recurrence, unrolled: this runs for every box read
        above, left = cost[-1], i
        row = [left]
        for j, c in enumerate(row_cost):
            left = min(above[j] + c, above[j + 1] + 1, left + 1)
            row.append(left)
        cost.append(row)
    pairs = []
    i, j = len(a), len(b)
    while i or j:  # ties: a pair, then an unseen name character, then a foreign read character
        if i and j and cost[i][j] == cost[i - 1][j - 1] + pair_cost[i - 1][j - 1]:
            i, j = i - 1, j - 1
            pairs.append((i, j))
        elif i and cost[i][j] == cost[i - 1][j] + 1:
            i -= 1
            pairs.append((i, None))
        else:
            j -= 1
            pairs.append((None, j))
    return tuple(reversed(pairs))


class EmbeddingModel:
    """The paper's template matcher: image -> feature vector with an ONNX model (e.g. ResNet-18 without its
    classifier), compared by cosine similarity."""

    def __init__(self, session: ort.InferenceSession) -> None:
        inp = session.get_inputs()[0]
        if len(inp.shape) != 4:
            raise ModelError(f"embedding model: input {inp.name!r} has shape {inp.shape}, expected N x 3 x 224 x 224")
        self.session = session
        self.input_name = inp.name
        self.batched = not isinstance(inp.shape[0], int) or inp.shape[0] != 1

    def embed(self, images: list[np.ndarray]) -> np.ndarray:
        """N x D unit feature vectors (a zero vector stays zero)."""
        x = np.stack([_imagenet_input(im) for im in images])
        if self.batched:
            out = self.session.run(None, {self.input_name: x})[0]
        else:
            out = np.concatenate([self.session.run(None, {self.input_name: x[i:i + 1]})[0] for i in range(len(x))])
        feats = out.reshape(len(images), -1).astype(np.float32)
        norms = np.linalg.norm(feats, axis=1, keepdims=True)
        return feats / np.where(norms > 0, norms, 1.0)


def _imagenet_input(image: np.ndarray) -> np.ndarray:
    resized = cv2.resize(image, (EMBED_SIZE, EMBED_SIZE), interpolation=cv2.INTER_LINEAR)
    rgb = resized[:, :, ::-1].astype(np.float32) / 255.0
    return ((rgb - IMAGENET_MEAN_RGB) / IMAGENET_STD_RGB).transpose(2, 0, 1)


@dataclass
class _Template:
    keypoints: np.ndarray          # K x 2, at FEATURE_HEIGHT_PX
    descriptors: np.ndarray | None
    text_region: np.ndarray        # 4 x 2 corners of the template's text, at FEATURE_HEIGHT_PX
    embedding: np.ndarray | None
    sign_to_text: float | None     # the sign's height over its main text line's ink height


class PoiMatcher:
    """Scores text boxes against a POI. Template features are computed once per PoiSpec and kept while it lives."""

    def __init__(self, accept_score: float = 0.5, embedding: EmbeddingModel | None = None,
                 find_text: Callable[[np.ndarray], list[TextBox]] | None = None,
                 known_names: Iterable[str] = ()) -> None:
        """`find_text(image)` detects the text boxes in a template (the detector); without it the whole template
        is taken as its text, and the sign's proportions are unknown. `known_names`: the text of every POI the
        robot knows (a word two of them share tells them apart less)."""
        self.accept_score = accept_score
        self.vocabulary = SignVocabulary(known_names)
        self.embedding = embedding
        self.find_text = find_text
        self.sift = cv2.SIFT_create(nfeatures=400)
        self.matcher = cv2.BFMatcher(cv2.NORM_L2)
        self._prepared: weakref.WeakKeyDictionary[PoiSpec, list[_Template]] = weakref.WeakKeyDictionary()

    def match(self, image: np.ndarray, boxes: list[TextBox], poi: PoiSpec) -> list[PoiMatch]:
        """Every box, and every run of boxes along one text line, scored; best first (ties: the taller box, i.e.
        the nearer sign)."""
        templates = self._templates(poi)
        weights = {"text": WEIGHTS["text"]}
        if templates:
            weights["features"] = WEIGHTS["features"]
            if self.embedding is not None:
                weights["embedding"] = WEIGHTS["embedding"]
        total_weight = sum(weights.values())
        vocabulary = self.vocabulary.including(poi.text)
        scored = []
        width = image.shape[1]
        for box in boxes + line_runs(boxes):
            # a box within half a letter of the image's side may be a sign cut there
            x0, x1, margin = box.quad[:, 0].min(), box.quad[:, 0].max(), box.height_px / 2
            text = text_evidence(box.text, poi.text, vocabulary, cut_start=bool(x0 <= margin),
                                 cut_end=bool(x1 >= width - 1 - margin))
            parts: dict[str, float | None] = {"text": text.score, "features": None, "embedding": None}
            reachable = (weights["text"] * max(text.score, text.hint) + total_weight - weights["text"]) / total_weight
            if templates and reachable >= self.accept_score:
                crop = rectified_crop(image, box.quad)
                parts["features"] = self.feature_score(crop, poi)
                if "embedding" in weights:
                    parts["embedding"] = self.embedding_score(crop, poi)
            visual = sum(w * (parts[k] or 0.0) for k, w in weights.items() if k != "text")
            score = (weights["text"] * text.score + visual) / total_weight
            if score < self.accept_score:
                hint = (weights["text"] * text.hint + visual) / total_weight
                score = max(score, min(hint, HINT_CEILING * self.accept_score))
            scored.append(PoiMatch(box, box.text, float(np.clip(score, 0.0, 1.0)), parts))
        return sorted(scored, key=lambda m: (m.score, m.box.height_px), reverse=True)

    def best(self, matches: list[PoiMatch]) -> PoiMatch | None:
        return matches[0] if matches and matches[0].score >= self.accept_score else None

    # --- templates -----------------------------------------------------------------------------------------------

    def _templates(self, poi: PoiSpec) -> list[_Template]:
        if poi not in self._prepared:
            self._prepared[poi] = [self._prepare(t) for t in poi.templates]
        return self._prepared[poi]

    def sign_to_text(self, poi: PoiSpec) -> float | None:
        """The sign's height over its text's height, from the templates (median), None when unknown."""
        ratios = [t.sign_to_text for t in self._templates(poi) if t.sign_to_text is not None]
        return float(np.median(ratios)) if ratios else None

    def _prepare(self, template: np.ndarray) -> _Template:
        scale = FEATURE_HEIGHT_PX / template.shape[0]
        small = cv2.resize(template, (max(8, round(template.shape[1] * scale)), FEATURE_HEIGHT_PX),
                           interpolation=cv2.INTER_AREA)
        kps, desc = self.sift.detectAndCompute(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), None)
        h, w = small.shape[:2]
        region = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
        sign_to_text = None
        boxes = self.find_text(template) if self.find_text is not None else []
        if boxes:
            pts = np.concatenate([b.quad for b in boxes]) * scale
            (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
            region = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float32)
            main = max(boxes, key=lambda b: b.height_px * b.width_px)
            sign_to_text = sign_to_text_ratio(template, main.quad)
        emb = self.embedding.embed([template])[0] if self.embedding is not None else None
        return _Template(np.array([k.pt for k in kps], np.float32).reshape(-1, 2), desc, region, emb, sign_to_text)

    # --- evidence --------------------------------------------------------------------------------------------------

    def feature_score(self, crop: np.ndarray, poi: PoiSpec) -> float:
        """Local-feature support of the crop by the POI's best template, in [0, 1] (0 without templates)."""
        templates = self._templates(poi)
        scale = FEATURE_HEIGHT_PX / crop.shape[0]
        small = cv2.resize(crop, (max(8, round(crop.shape[1] * scale)), FEATURE_HEIGHT_PX),
                           interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_CUBIC)
        kps, desc = self.sift.detectAndCompute(cv2.cvtColor(small, cv2.COLOR_BGR2GRAY), None)
        if desc is None or len(kps) < MIN_GOOD_MATCHES:
            return 0.0
        pts = np.array([k.pt for k in kps], np.float32)
        h, w = small.shape[:2]
        crop_rect = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
        return max((self._support(pts, desc, t, crop_rect) for t in templates), default=0.0)

    def _support(self, pts: np.ndarray, desc: np.ndarray, t: _Template, crop_rect: np.ndarray) -> float:
        if t.descriptors is None or len(t.descriptors) < 2:
            return 0.0
        pairs = self.matcher.knnMatch(t.descriptors, desc, k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < RATIO_TEST * p[1].distance]
        if len(good) < MIN_GOOD_MATCHES:
            return 0.0
        src = t.keypoints[[m.queryIdx for m in good]]
        dst = pts[[m.trainIdx for m in good]]
        H, inlier_mask = cv2.findHomography(src, dst, cv2.RANSAC, RANSAC_REPROJ_PX)
        if H is None:
            return 0.0
        inliers = int(inlier_mask.sum())
        projected = cv2.perspectiveTransform(t.text_region.reshape(1, 4, 2), H).reshape(4, 2)
        if not cv2.isContourConvex(projected.astype(np.float32)):
            return 0.0  # a folded or mirrored mapping is no view of the template
        overlap = quad_iou(projected, crop_rect)
        return float(inliers / len(good) * min(1.0, inliers / FULL_INLIERS) * overlap)

    def embedding_score(self, crop: np.ndarray, poi: PoiSpec) -> float:
        """The paper's score: best cosine similarity of the crop's embedding to a template's, clipped to [0, 1]."""
        if self.embedding is None:
            raise ValueError("no embedding model configured (perception.embedding_model)")
        templates = self._templates(poi)
        if not templates:
            return 0.0
        feat = self.embedding.embed([crop])[0]
        return float(np.clip(max(float(feat @ t.embedding) for t in templates), 0.0, 1.0))

