"""Which scripts a recogniser reads, from its own dictionary: the shipped PP-OCRv4 recogniser reads Latin and digits
but no Hangul syllables, a text's unread characters are named by script, the dictionary read from the ONNX file
without onnxruntime is the one the recogniser loads, and `gope models` says what each recogniser reads."""

from __future__ import annotations

import contextlib
import io
import json
import re
import unicodedata

import onnx
import pytest
from onnx import TensorProto, helper

from agent.app.cli import main
from agent.perception.models import ensure_models, onnx_session
from agent.perception.scripts import (ctc_dictionary, known_characters, onnx_metadata, script_of, scripts_of,
                                      unread_characters)
from agent.perception.text_normalize import normalize_text, text_similarity
from agent.perception.text_recognition import TextRecognizer


@pytest.fixture(scope="module")
def recognizer():
    return TextRecognizer(onnx_session(ensure_models()["rec"], "text recognition model"))


@pytest.mark.parametrize("char, script", [
    ("A", "Latin"), ("z", "Latin"), ("É", "Latin"), ("7", "Digits"), ("中", "Han"), ("々", "Han"),
    ("가", "Hangul"), ("ㄱ", "Hangul Jamo"), ("ᄀ", "Hangul Jamo"), ("あ", "Hiragana"), ("カ", "Katakana"),
    ("ー", "Katakana"), ("Ж", "Cyrillic"), ("λ", "Greek"), ("ب", "Arabic"), ("ก", "Thai"), ("\ue000", "Unknown"),
])
def test_the_script_of_a_character(char, script):
    assert script_of(char) == script


def test_the_shipped_recogniser_reads_latin_and_digits_but_no_hangul(recognizer):
    """From the dictionary the recogniser itself loads (the model's metadata, through onnxruntime)."""
    dictionary = recognizer.characters[1:-1]  # without the CTC blank and the final space
    scripts = scripts_of(dictionary)
    assert scripts["Latin"] >= 26 and scripts["Digits"] == 10 and scripts["Han"] > 5000
    assert "Hangul" not in scripts  # not one syllable: a Korean sign reads empty or as something else
    known = known_characters(dictionary)
    assert set("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789") <= known
    hangul = [chr(c) for c in range(0xAC00, 0xD7A4)]  # every precomposed syllable
    assert not known & set(hangul)
    assert unread_characters("Cafe Pascucci 2", known) == {}
    assert unread_characters("카페 Pascucci 카페", known) == {"Hangul": "카페"}  # each once, in text order


def test_the_dictionary_read_without_onnxruntime_is_the_one_the_recogniser_loads(recognizer):
    assert ctc_dictionary(ensure_models()["rec"]) == recognizer.characters[1:-1]


def test_onnx_metadata_is_read_from_the_file(tmp_path):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3])
    model = helper.make_model(helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x],
                                                [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3])]),
                              opset_imports=[helper.make_opsetid("", 13)], producer_name="test", doc_string="d")
    helper.set_model_props(model, {"character": "가\nA\n1", "other": "x" * 300})
    onnx.save(model, str(tmp_path / "m.onnx"))
    assert onnx_metadata(tmp_path / "m.onnx") == {"character": "가\nA\n1", "other": "x" * 300}
    assert ctc_dictionary(tmp_path / "m.onnx") == ["가", "A", "1"]
    helper.set_model_props(model, {})
    onnx.save(model, str(tmp_path / "none.onnx"))
    with pytest.raises(ValueError, match="no 'character' entry"):
        ctc_dictionary(tmp_path / "none.onnx")
    (tmp_path / "cut.onnx").write_bytes((tmp_path / "m.onnx").read_bytes()[:-5])
    with pytest.raises(ValueError, match="not an ONNX file"):
        onnx_metadata(tmp_path / "cut.onnx")


def test_matching_keeps_hangul_and_composes_jamo():
    """What a Hangul reader outputs is compared as it is: syllables kept, a decomposed read equal to the sign."""
    decomposed = unicodedata.normalize("NFD", "카페")
    assert len(decomposed) == 4 and normalize_text(decomposed) == normalize_text("카페") == "카페"
    assert text_similarity("카 페", "카페") == 1.0 and text_similarity("카폐", "카페") == 0.5
    assert unread_characters(decomposed, known_characters(["카", "페"])) == {}


def test_gope_models_says_which_scripts_the_recogniser_reads(recognizer):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["models", "--json"]) == 0
    rec = next(m for m in json.loads(out.getvalue())["models"] if m["name"] == "rec")
    assert rec["scripts"] == scripts_of(recognizer.characters[1:-1])
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["models"]) == 0
    lines = out.getvalue().splitlines()
    reads = lines[[line.split()[0] for line in lines].index("rec") + 1]
    assert reads.startswith("  reads Han ") and "Latin" in reads and "Digits 10" in reads
    assert not re.search(r"Hangul \d", reads)
