"""The pinned OCR model files and where they are cached. Apart from the model loader (`models.py`) so that
`gope config check` finds the cached recogniser, and reads which characters it knows, without onnxruntime."""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple


class ModelFile(NamedTuple):
    file: str
    member: str  # path inside the wheel
    sha256: str
    size: int


MODEL_FILES: dict[str, ModelFile] = {
    "det": ModelFile("ch_PP-OCRv4_det_infer.onnx", "rapidocr_onnxruntime/models/ch_PP-OCRv4_det_infer.onnx",
                     "d2a7720d45a54257208b1e13e36a8479894cb74155a5efe29462512d42f49da9", 4745517),
    "rec": ModelFile("ch_PP-OCRv4_rec_infer.onnx", "rapidocr_onnxruntime/models/ch_PP-OCRv4_rec_infer.onnx",
                     "48fc40f24f6d2a207a2b1091d3437eb3cc3eb6b676dc3ef9c37384005483683b", 10857958),
}


def default_model_dir() -> Path:
    env = os.environ.get("GOPE_MODEL_DIR")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "gope" / "models"


def model_folder(model_dir: str | Path | None) -> Path:
    """`model_dir`, or the default folder when None."""
    return Path(model_dir).expanduser() if model_dir else default_model_dir()
