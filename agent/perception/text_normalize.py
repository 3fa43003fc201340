"""Text comparison for POI matching: normalise what OCR reads and what the POI says, then an edit-distance score.

Normalisation: Unicode NFKC (full-width forms become ASCII), upper case, only letters and digits kept (spaces and
punctuation are how a sign is laid out, not what it says), and look-alike characters that OCR confuses folded to
one representative, on both sides, so "CAFE P4SCUCC1" and "Cafe Pascucci" differ by one character, not two.
"""

from __future__ import annotations

import unicodedata

# Each group of characters OCR mistakes for one another, folded to its first member (after upper-casing).
LOOKALIKE_GROUPS = ("O0Q", "I1L", "S5", "B8", "Z2", "G6")
_FOLD = {c: group[0] for group in LOOKALIKE_GROUPS for c in group[1:]}


def canonical_text(text: str) -> str:
    """Upper case letters and digits only (NFKC first: full-width forms become ASCII, Hangul jamo sequences
    compose into syllables), before look-alikes are folded."""
    return "".join(c for c in unicodedata.normalize("NFKC", text).upper() if c.isalnum())


def normalize_text(text: str) -> str:
    """Upper case letters and digits only, look-alikes folded."""
    return "".join(_FOLD.get(c, c) for c in canonical_text(text))


def edit_distance(a: str, b: str) -> int:
    """Levenshtein distance (insertions, deletions, substitutions, each costing 1)."""
    if len(a) < len(b):
        a, b = b, a
    previous = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        current = [i]
        for j, cb in enumerate(b, 1):
            current.append(min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + (ca != cb)))
        previous = current
    return previous[-1]


def text_similarity(read: str, expected: str) -> float:
    """1 - normalised edit distance of the normalised texts, in [0, 1]; 0 when either is empty."""
    a, b = normalize_text(read), normalize_text(expected)
    if not a or not b:
        return 0.0
    return 1.0 - edit_distance(a, b) / max(len(a), len(b))
