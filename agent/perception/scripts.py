"""Which scripts a text recogniser reads and which a text needs, from the recogniser's own dictionary.

A recogniser can only ever output the characters of its dictionary (a CTC model's class list, a Tesseract
language's unicharset), so a POI whose text has a character in none of them cannot be matched on its text. Both
sides are compared as matching compares them (`text_normalize.canonical_text`: NFKC, upper case, letters and digits
only), so punctuation, spaces and letter case never count. A character's script comes from its Unicode name, whose
first word names the script for letters ("HANGUL SYLLABLE GA", "LATIN CAPITAL LETTER A"), with the exceptions
below. The dictionary of a CTC model is read from the ONNX file's metadata without onnxruntime, so `gope config
check` stays light.
"""

from __future__ import annotations

import io
import unicodedata
from pathlib import Path
from typing import BinaryIO, Iterable

from agent.perception.text_normalize import canonical_text

CHARACTER_KEY = "character"  # a PP-OCR recognition model's metadata entry: its characters, one a line

# The Tesseract language that reads a script the main recogniser lacks, for a message's example.
LANGUAGE_FOR_SCRIPT = {"Hangul": "kor", "Hiragana": "jpn", "Katakana": "jpn", "Cyrillic": "rus", "Greek": "ell",
                       "Arabic": "ara", "Hebrew": "heb", "Thai": "tha", "Devanagari": "hin"}

# Unicode names whose first word(s) are not the script's name, or that split one script as a reader sees it: a
# recogniser that knows a few Hangul letters (jamo) still cannot read a sign written in syllables.
_SCRIPT_BY_PREFIX = (("DIGIT", "Digits"), ("CJK", "Han"), ("IDEOGRAPHIC", "Han"), ("HANGUL SYLLABLE", "Hangul"),
                     ("HANGUL", "Hangul Jamo"), ("KATAKANA-HIRAGANA", "Katakana"), ("MODIFIER", "Common"),
                     ("CARON", "Common"))


def script_of(char: str) -> str:
    """The script of one character as a sign reader sees it: "Latin", "Digits", "Han", "Hangul", "Katakana", ..."""
    name = unicodedata.name(char, "")
    if not name:
        return "Unknown"
    for prefix, script in _SCRIPT_BY_PREFIX:
        if name == prefix or name.startswith(prefix + " "):
            return script
    return name.split()[0].title()


def known_characters(dictionary: Iterable[str]) -> frozenset[str]:
    """The characters a recogniser with this dictionary (its entries, each one or more characters) can output, as
    matching compares them."""
    return frozenset(c for entry in dictionary for c in canonical_text(entry))


def scripts_of(dictionary: Iterable[str]) -> dict[str, int]:
    """How many characters of each script a dictionary holds (as matching compares them), most first."""
    counts: dict[str, int] = {}
    for c in known_characters(dictionary):
        counts[script_of(c)] = counts.get(script_of(c), 0) + 1
    return dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))


def unread_characters(text: str, known: frozenset[str]) -> dict[str, str]:
    """The characters of `text` not in `known` (see known_characters), by script, each once, in text order."""
    missing: dict[str, str] = {}
    for c in dict.fromkeys(canonical_text(text)):
        if c not in known:
            missing[script_of(c)] = missing.get(script_of(c), "") + c
    return missing


def describe_scripts(counts: dict[str, int]) -> str:
    """"Han 6280, Latin 26, Digits 10" for a person."""
    return ", ".join(f"{script} {n}" for script, n in counts.items()) or "nothing"


# --- a CTC model's dictionary, from its ONNX file ----------------------------------------------------------------

_METADATA_PROPS = 14  # onnx.proto: ModelProto.metadata_props, repeated StringStringEntryProto {key = 1; value = 2}


def ctc_dictionary(path: str | Path) -> list[str]:
    """The characters of a PP-OCR recognition model (ONNX), one entry per class between the CTC blank and the
    final space, as `TextRecognizer` reads them. Raises ValueError for a file that is no such model."""
    metadata = onnx_metadata(path)
    if CHARACTER_KEY not in metadata:
        raise ValueError(f"{path}: no '{CHARACTER_KEY}' entry in its metadata, so its character set is unknown")
    return metadata[CHARACTER_KEY].splitlines()


def onnx_metadata(path: str | Path) -> dict[str, str]:
    """The metadata entries of an ONNX file, read from its protobuf encoding: the model's top-level fields are
    walked and every other one (the graph with its weights, most of the file) is skipped unread. Raises
    ValueError for a file that is not protobuf."""
    metadata: dict[str, str] = {}
    with open(path, "rb") as f:
        for field, value in _fields(f, Path(path).stat().st_size, read={_METADATA_PROPS}):
            if field == _METADATA_PROPS and isinstance(value, bytes):
                entry = {k: v for k, v in _fields(io.BytesIO(value), len(value), read={1, 2}) if isinstance(v, bytes)}
                try:
                    metadata[entry.get(1, b"").decode()] = entry.get(2, b"").decode()
                except UnicodeDecodeError:
                    raise ValueError(f"{path}: a metadata entry is not UTF-8 text") from None
    return metadata


def _fields(f: BinaryIO, size: int, read: set[int]) -> Iterable[tuple[int, int | bytes | None]]:
    """(field number, value) of each field of one protobuf message: varints as ints, the length-delimited fields
    numbered in `read` as bytes, any other length-delimited or fixed-width field skipped (None)."""
    while f.tell() < size:
        tag = _varint(f)
        field, wire = tag >> 3, tag & 7
        if wire == 0:
            yield field, _varint(f)
        elif wire == 2:
            length = _varint(f)
            if f.tell() + length > size:
                raise ValueError("not an ONNX file: a field runs past the end")
            if field in read:
                yield field, f.read(length)
            else:
                f.seek(length, io.SEEK_CUR)
                yield field, None
        elif wire in (1, 5):
            f.seek(8 if wire == 1 else 4, io.SEEK_CUR)
            yield field, None
        else:
            raise ValueError(f"not an ONNX file: protobuf wire type {wire}")


def _varint(f: BinaryIO) -> int:
    value = shift = 0
    while True:
        byte = f.read(1)
        if not byte:
            raise ValueError("not an ONNX file: it ends inside a number")
        value |= (byte[0] & 0x7F) << shift
        if byte[0] < 0x80:
            return value
        shift += 7
        if shift > 63:
            raise ValueError("not an ONNX file: a number longer than 64 bits")
