"""The depth sources a robot config may name (`depth.source`), apart from the config engine so that the command
line's choices cost no import of it."""

from __future__ import annotations

import typing
from typing import Literal

DepthSource = Literal["monocular", "stereo", "sim", "geometric"]
DEPTH_SOURCES: tuple[str, ...] = typing.get_args(DepthSource)
