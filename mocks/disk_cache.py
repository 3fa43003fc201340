"""What the simulator derives from a world and keeps on disk: the street's textures, the signs' templates.

Generating them takes seconds per process (every `gope dry-run`, every benchmark worker), and they change only with
the world, the camera and the simulator's code, all of which are in the key. An unreadable or unwritable cache just
computes them again; writes are atomic, so parallel runs never read half a file.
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
            return {name: stored[name] for name in stored.files}
    except (OSError, ValueError, KeyError):
        return None


def store_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f"{path.stem}.{os.getpid()}.partial.npz")
        np.savez(partial, **arrays)
        os.replace(partial, path)
    except OSError:
        pass
