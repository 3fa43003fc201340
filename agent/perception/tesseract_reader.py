"""A second text recogniser for the scripts the main one lacks: Tesseract, run as the `tesseract` program.

The pipeline hands it the boxes the main recogniser read empty or doubtfully (`perception.fallback_reader`). All of
a frame's crops go to one `tesseract` process (its language model loads once), written as PPM images into a
temporary folder and named in a list file; each is read as one text line (`--psm 7`) by the LSTM engine only
(`--oem 1`), so a language's LSTM unicharset is the whole of what it can read. A read's confidence is Tesseract's
word confidence averaged over the characters, in [0, 1]. Standard library only: `gope config check`
uses the checks here without the perception stack.
"""

from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # crops are only passed through: `gope config check` imports this module without numpy
    import numpy as np

TESSDATA_LSTM, TESSDATA_LSTM_UNICHARSET = 17, 21  # tessdatamanager.h: TessdataType, the components of a file
# A unicharset's first entries are Tesseract's own markers, not characters (unicharset.h: kSpecialUnicharCodes;
# the space is written "NULL").
SPECIAL_UNICHARS = ("NULL", "Joined", "|Broken|0|1")
LIST_LANGS = re.compile(r'"(?P<dir>[^"]+)"')  # List of available languages in "/usr/share/.../tessdata/" (3):
RUN_TIMEOUT_S = 60.0
# OpenMP threads spin while they wait: on two shared cores they made six crops take 1.25 s instead of 0.30 s.
RUN_ENV = {"OMP_THREAD_LIMIT": "1"}


@dataclass(frozen=True)
class TesseractSetup:
    """The `tesseract` found on PATH: its binary, its language folder and the languages installed there."""

    binary: str
    tessdata: Path
    languages: tuple[str, ...]

    def traineddata(self, language: str) -> Path:
        return self.tessdata / f"{language}.traineddata"


def find_tesseract() -> TesseractSetup | None:
    """The `tesseract` on PATH and its languages (`tesseract --list-langs`); None when there is none (or it does
    not answer)."""
    binary = shutil.which("tesseract")
    if binary is None:
        return None
    try:
        done = subprocess.run([binary, "--list-langs"], capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                              env={**os.environ, **RUN_ENV})
    except (OSError, subprocess.TimeoutExpired):
        return None
    lines = (done.stdout + done.stderr).splitlines()  # older versions print the list on stderr
    for i, line in enumerate(lines):
        folder = LIST_LANGS.search(line) if line.startswith("List of available languages") else None
        if folder:
            return TesseractSetup(binary, Path(folder["dir"]), tuple(l.strip() for l in lines[i + 1:] if l.strip()))
    return None


def install_hint(languages: tuple[str, ...] | list[str], binary: bool = True) -> str:
    """The Debian command that installs these languages' data, and the program itself when `binary`."""
    packages = (["tesseract-ocr"] if binary else []) + [f"tesseract-ocr-{l.lower().replace('_', '-')}"
                                                        for l in languages if "/" not in l]
    return "apt-get install " + " ".join(packages)


def unavailable(setup: TesseractSetup | None, languages: tuple[str, ...] | list[str]) -> str | None:
    """Why Tesseract cannot read `languages` here, with the fix; None when it can."""
    if setup is None:
        return f"no `tesseract` program on PATH; install it: {install_hint(languages)}"
    missing = [l for l in languages if l not in setup.languages]
    if missing:
        fix = install_hint(missing, binary=False) if all("/" not in l for l in missing) else \
            f"put its .traineddata into {setup.tessdata}"
        return (f"tesseract has no {', '.join(missing)} language data (it has {', '.join(setup.languages) or 'none'}"
                f"); install it: {fix}")
    for language in languages:
        try:
            lstm = _components(setup.traineddata(language)).get(TESSDATA_LSTM)
        except (OSError, ValueError) as exc:
            return f"{setup.traineddata(language)}: {exc}"
        if lstm is None:
            return (f"{setup.traineddata(language)} has no LSTM model (a legacy-only file), and only the LSTM "
                    f"engine is run: use a language from tessdata or tessdata_fast")
    return None


def language_dictionary(path: str | Path) -> list[str]:
    """The characters a Tesseract language reads: its LSTM unicharset's entries, without Tesseract's markers.
    Raises ValueError for a file that is no traineddata with an LSTM model."""
    where = _components(Path(path)).get(TESSDATA_LSTM_UNICHARSET)
    if where is None:
        raise ValueError("no LSTM model (a legacy-only file)")
    with open(path, "rb") as f:
        f.seek(where[0])
        lines = f.read(where[1]).decode("utf-8", "replace").splitlines()
    entries = [line.split(" ", 1)[0] for line in lines[1:]]  # line 0 is the count; each line starts with its unichar
    return [e for e in entries if e and e not in SPECIAL_UNICHARS]


def _components(path: Path) -> dict[int, tuple[int, int]]:
    """Offset and size of each component of a traineddata file: an int32 count, that many int64 offsets (-1 for
    an absent one), then the components in order."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(4)
        count = struct.unpack("<i", head)[0] if len(head) == 4 else -1
        if not 0 < count < 100:
            raise ValueError("not a Tesseract traineddata file")
        offsets = struct.unpack(f"<{count}q", f.read(8 * count))
    present = sorted(o for o in offsets if o >= 0)
    if any(o > size for o in present):
        raise ValueError("not a Tesseract traineddata file (cut short)")
    ends = {o: next((p for p in present if p > o), size) for o in present}
    return {i: (o, ends[o] - o) for i, o in enumerate(offsets) if o >= 0}


class TesseractReader:
    """Reads text crops with Tesseract in the given languages (in order; the first is the main one)."""

    def __init__(self, setup: TesseractSetup, languages: tuple[str, ...]) -> None:
        self.setup, self.languages = setup, languages

    def read(self, crops: list[np.ndarray]) -> list[tuple[str, float]]:
        """(text, confidence in [0, 1]) of each BGR uint8 crop, ("", 0.0) where nothing was read. Raises
        RuntimeError when Tesseract fails."""
        if not crops:
            return []
        with tempfile.TemporaryDirectory(prefix="gope-tesseract-") as tmp:
            paths = []
            for i, crop in enumerate(crops):
                paths.append(Path(tmp) / f"{i}.ppm")
                paths[-1].write_bytes(_ppm(crop))
            listing = Path(tmp) / "crops.txt"
            listing.write_text("".join(f"{p}\n" for p in paths))
            cmd = [self.setup.binary, str(listing), "stdout", "--oem", "1", "--psm", "7",
                   "-l", "+".join(self.languages), "tsv"]
            try:
                done = subprocess.run(cmd, capture_output=True, timeout=RUN_TIMEOUT_S, env={**os.environ, **RUN_ENV})
            except subprocess.TimeoutExpired:
                raise RuntimeError(f"tesseract read {len(crops)} text box(es) for more than {RUN_TIMEOUT_S:g} s") from None
        if done.returncode != 0:
            why = done.stderr.decode("utf-8", "replace").strip().splitlines()
            raise RuntimeError(f"tesseract failed (exit {done.returncode}): {why[-1] if why else 'no message'}")
        return _reads(done.stdout.decode("utf-8", "replace"), len(crops))


def _ppm(crop: np.ndarray) -> bytes:
    """A BGR uint8 image as a binary PPM (RGB), which Tesseract reads as it is."""
    if crop.ndim != 3 or crop.shape[2] != 3 or crop.dtype != "uint8":
        raise ValueError(f"a text crop must be H x W x 3 uint8 BGR, got shape {crop.shape} dtype {crop.dtype}")
    h, w = crop.shape[:2]
    return b"P6\n%d %d\n255\n" % (w, h) + crop[:, :, ::-1].tobytes()  # tobytes copies in C order


def _reads(tsv: str, pages: int) -> list[tuple[str, float]]:
    """Each page's words of Tesseract's TSV output (level, page_num, ..., conf, text), as one text and its
    character-weighted confidence."""
    words: list[list[tuple[str, float]]] = [[] for _ in range(pages)]
    for line in tsv.splitlines()[1:]:
        cells = line.split("\t")
        if len(cells) == 12 and cells[0] == "5" and cells[11].strip() and 1 <= int(cells[1]) <= pages:
            words[int(cells[1]) - 1].append((cells[11].strip(), max(0.0, float(cells[10])) / 100.0))
    reads = []
    for page in words:
        chars = sum(len(w) for w, _ in page)
        reads.append((" ".join(w for w, _ in page), sum(len(w) * c for w, c in page) / chars if chars else 0.0))
    return reads
