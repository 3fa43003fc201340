"""The error every bad input becomes: a config, a world or a calibration file, a command-line value."""

from __future__ import annotations

from typing import Any

# Values echoed in messages are cut to this: a message is one line, whatever the file holds.
MAX_SHOWN_CHARS = 60


class _Missing:
    """Marks a key that is absent (as opposed to present with the value None)."""

    def __repr__(self) -> str:
        return "<missing>"


MISSING = _Missing()


def shown(value: Any) -> str:
    """The value as a message shows it: its repr, cut to MAX_SHOWN_CHARS."""
    text = repr(value)
    return text if len(text) <= MAX_SHOWN_CHARS else text[:MAX_SHOWN_CHARS - 1] + "…"


class ConfigError(ValueError):
    """Bad input in a config or world file. `str()` is the whole message for a person: one line per problem.

    `source`, `key`, `value` and `expected` describe the first problem; `problems` holds them all.
    """

    def __init__(self, source: str, key: str, value: Any, expected: str) -> None:
        self.source, self.key, self.value, self.expected = source, key, value, expected
        self.problems: tuple[ConfigError, ...] = (self,)
        where = f"{source}: {key}" if key else source
        super().__init__(f"{where}{'' if value is MISSING else ' = ' + shown(value)}: {expected}")

    @classmethod
    def of(cls, problems: list["ConfigError"]) -> "ConfigError":
        """One error carrying several problems, a line each."""
        first = problems[0]
        error = cls(first.source, first.key, first.value, first.expected)
        error.problems = tuple(problems)
        error.args = ("\n".join(str(p) for p in problems),)
        return error
