"""The run's event log: one JSON object per line, flushed after each event so a killed run leaves a readable log."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable


def jsonable(value: Any) -> Any:
    """Plain JSON types only; non-finite floats become null (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if hasattr(value, "item") and callable(value.item):  # numpy scalars
        return jsonable(value.item())
    return value


class RunLog:
    """Append-only JSONL log. `echo` (e.g. print) receives a one-line human summary of events that have one."""

    def __init__(self, path: Path | None, clock_now: Callable[[], float],
                 echo: Callable[[str], None] | None = None) -> None:
        self.path = path
        self._now = clock_now
        self._echo = echo
        self.events: list[dict[str, Any]] = []
        self.listeners: list[Callable[[dict[str, Any]], None]] = []  # called with each record, after it is written
        self._file = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._file = path.open("w", encoding="utf-8")

    def event(self, kind: str, message: str | None = None, **data: Any) -> dict[str, Any]:
        record = {"t_s": round(self._now(), 4), "event": kind, **jsonable(data)}
        if message:
            record["message"] = message
        self.events.append(record)
        if self._file is not None:
            self._file.write(json.dumps(record) + "\n")
            self._file.flush()
        if message and self._echo is not None:
            self._echo(message)
        for listener in self.listeners:
            listener(record)
        return record

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> "RunLog":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


