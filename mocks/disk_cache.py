"""What the simulator derives from a world and keeps on disk: the street's textures, the signs' templates.

Generating them takes seconds per process (every `gope dry-run`, every benchmark worker), and they change only with
the world, the camera and the simulator's code, all of which are in the key. An unreadable or unwritable cache just
computes them again; writes are atomic, so parallel runs never read half a file. Each kind keeps at most
MAX_KIND_BYTES: after a write the least recently used files go (a street's scene is ~80 MB, and every new version of
the simulator's code keys new ones).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any, Iterable

import numpy as np

# What the derived data is made from besides its inputs: a change to any of these files computes it anew.
SIMULATOR_CODE = tuple(Path(__file__).with_name(n) for n in ("renderer.py", "textures.py", "sign_templates.py",
                                                               "world.py"))
MAX_KIND_BYTES = 1 << 30


def cache_dir(kind: str) -> Path:
    """$GOPE_CACHE_DIR/<kind>, else ~/.cache/gope/<kind>."""
    return Path(os.environ.get("GOPE_CACHE_DIR") or Path.home() / ".cache" / "gope") / kind


def cache_path(kind: str, inputs: Any, code: Iterable[Path] = SIMULATOR_CODE) -> Path:
    """The file for `inputs` (anything with a faithful repr: frozen dataclasses, tuples, numbers)."""
    digest = hashlib.sha256(repr(inputs).encode())
    for path in code:
        digest.update(path.read_bytes())
    return cache_dir(kind) / f"{digest.hexdigest()[:32]}.npz"


def load_arrays(path: Path) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path) as stored:
            arrays = {name: stored[name] for name in stored.files}
        os.utime(path)  # used: the last to be pruned
        return arrays
    except (OSError, ValueError, KeyError):
        return None


def store_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f"{path.stem}.{os.getpid()}.partial.npz")
        np.savez(partial, **arrays)
        os.replace(partial, path)
        _prune(path.parent, keep=path)
    except OSError:
        pass


def _prune(folder: Path, keep: Path) -> None:
    """Least recently used files first, until the folder holds at most MAX_KIND_BYTES (never `keep`)."""
    files = sorted((p for p in folder.glob("*.npz") if p != keep and ".partial." not in p.name),
                   key=lambda p: p.stat().st_mtime)
    total = sum(p.stat().st_size for p in files) + keep.stat().st_size
    for old in files:
        if total <= MAX_KIND_BYTES:
            break
        total -= old.stat().st_size
        old.unlink(missing_ok=True)
