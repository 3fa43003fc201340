"""The planning methods a robot config may name (`planner.method`): `exact` (the viewpoint's own geometry) or
`paper` (the paper's equations), both in `agent.geometry`. Apart from the planner, as `agent.depth_source` is apart
from perception, so that reading a config or listing the command line's choices costs no import of it."""

from __future__ import annotations

import typing
from typing import Literal

Method = Literal["exact", "paper"]
METHODS: tuple[str, ...] = typing.get_args(Method)
