"""`gope config check` against what the configured recognisers can read: a POI whose text they cannot read is
matched by its templates only (a warning), or never (an error naming its key, status 2); a configured fallback
reader must be installed, and the fix is named."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import yaml

from agent.app.cli import main
from agent.app.robot_config import ROBOT_CONFIG_DIR
from agent.perception.models import ensure_models
from agent.perception.tesseract_reader import find_tesseract, unavailable
from tests.agent.test_tesseract_reader import required

KOREAN = {"kind": "tesseract", "languages": ["kor"]}


@pytest.fixture(autouse=True)
def cached_models():
    ensure_models()  # what the recogniser reads comes from its cached model


def _config(tmp_path: Path, pois: list[dict], fallback_reader: dict | None = None) -> Path:
    data = yaml.safe_load((ROBOT_CONFIG_DIR / "turtlebot3_burger.yaml").read_text())
    data["pois"] = pois
    if fallback_reader is not None:
        data["perception"] = {"fallback_reader": fallback_reader}
    (tmp_path / "sign.png").write_bytes(b"checked for existence only")
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True))
    return path


def _check(capsys, path: Path, *options: str) -> tuple[int, str, list[str]]:
    code = main(["config", "check", str(path), *options])
    out, err = capsys.readouterr()
    return code, out, err.splitlines()


def test_a_poi_nothing_reads_is_matched_by_its_templates_or_never(tmp_path, capsys):
    path = _config(tmp_path, [{"name": "Lotte", "text": "LOTTE TOUR"},
                              {"name": "Cafe", "text": "카페", "templates": ["sign.png"]},
                              {"name": "GS25", "text": "GS25 편의점"},
                              {"name": "Kimbap", "text": "김밥천국"}])
    code, out, err = _check(capsys, path)
    assert code == 2 and out == ""
    cafe, gs25, kimbap = err
    assert cafe.startswith(f"gope: warning: {path}: pois[1] 'Cafe': no configured recogniser (")
    assert "reads Hangul '카페': it is matched by its templates only" in cafe and "languages: [kor]" in cafe
    assert "pois[2] 'GS25'" in gs25 and "Hangul '편의점': only 'GS25' of its text can match" in gs25
    assert kimbap.startswith(f"gope: error: {path}: pois[3].text = '김밥천국': POI 'Kimbap': no templates")
    assert "Hangul '김밥천국'" in kimbap and "never matched" in kimbap and kimbap.endswith("languages [kor]")

    path = _config(tmp_path, [{"name": "Cafe", "text": "카페", "templates": ["sign.png"]}])
    code, out, err = _check(capsys, path, "--json")
    assert code == 0 and err == []
    (warning,) = json.loads(out)["warnings"]
    assert "pois[0] 'Cafe'" in warning and "templates only" in warning


def test_latin_pois_check_quietly(tmp_path, capsys):
    path = _config(tmp_path, [{"name": "Lotte", "text": "LOTTE TOUR"}, {"name": "GS25", "text": "ＧＳ２５ (24h)"}])
    assert _check(capsys, path)[::2] == (0, [])


def test_an_uncached_recogniser_is_said_to_leave_the_pois_unchecked(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("GOPE_MODEL_DIR", str(tmp_path / "empty"))
    code, out, (line,) = _check(capsys, _config(tmp_path, [{"name": "Kimbap", "text": "김밥천국"}]))
    assert code == 0 and "not checked" in line and "gope models fetch" in line


def test_a_fallback_reader_that_is_not_installed_names_the_fix(tmp_path, capsys, monkeypatch):
    path = _config(tmp_path, [{"name": "Cafe", "text": "카페"}], KOREAN)
    monkeypatch.setenv("PATH", str(Path(sys.executable).parent))  # no tesseract there
    code, _, (line,) = _check(capsys, path)
    assert code == 2
    assert line.startswith(f"gope: error: {path}: perception.fallback_reader.languages = ['kor']: no `tesseract`")
    assert line.endswith("install it: apt-get install tesseract-ocr tesseract-ocr-kor")


def test_with_the_korean_fallback_reader_a_hangul_poi_checks_ok(tmp_path, capsys):
    required(unavailable(find_tesseract(), ["kor"]))
    path = _config(tmp_path, [{"name": "Cafe", "text": "카페"}, {"name": "Mac", "text": "マクドナルド"}], KOREAN)
    code, out, (mac,) = _check(capsys, path)
    assert code == 0 and out.startswith(f"{path}: ok")
    assert "pois[1] 'Mac'" in mac and "tesseract kor) reads Katakana" in mac and "languages: [jpn]" in mac
    path = _config(tmp_path, [{"name": "Cafe", "text": "카페"}], {**KOREAN, "languages": ["kor", "xx_nowhere"]})
    code, _, (line,) = _check(capsys, path)
    assert code == 2 and "perception.fallback_reader.languages = ['kor', 'xx_nowhere']: tesseract has no xx_" in line
    assert line.endswith("install it: apt-get install tesseract-ocr-xx-nowhere")
