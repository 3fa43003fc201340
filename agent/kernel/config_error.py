"""The error every bad input becomes: a config, a world or a calibration file, a command-line value."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

# Values echoed in messages are cut to this: a message is one line, whatever the file holds.
MAX_SHOWN_CHARS = 60
# ... and so are key paths (an unknown key may be of any length) and what was expected (a check may quote names
# from the file), so that a line stays under 300 characters with any file name a person types.
MAX_KEY_CHARS = 60
MAX_EXPECTED_CHARS = 150


class _Missing:
    """Marks a key that is absent (as opposed to present with the value None)."""

    def __repr__(self) -> str:
        return "<missing>"

    def __reduce__(self) -> str:  # unpickled as the one MISSING, so `is MISSING` holds in another process too
        return "MISSING"


MISSING = _Missing()


def shown(value: Any) -> str:
    """The value as a message shows it: its repr, cut to MAX_SHOWN_CHARS."""
    return cut(repr(value), MAX_SHOWN_CHARS)


def cut(text: str, limit: int) -> str:
    """`text`, cut to `limit` characters with an ellipsis, on one line."""
    text = " ".join(text.split()) if "\n" in text else text
    return text if len(text) <= limit else text[:limit - 1] + "…"


class ConfigError(ValueError):
    """Bad input in a config or world file. `str()` is the whole message for a person: one line per problem.

    `source`, `key`, `value` and `expected` describe the first problem; `problems` holds them all. The message
    cuts the key, the value and what was expected to a line; the attributes keep them whole.

    A section's own check (`__post_init__`) raises one with an empty `source` and a key relative to the section:
    `validation.build` names the file and the whole key path.
    """

    def __init__(self, source: str, key: str, value: Any, expected: str) -> None:
        self.source, self.key, self.value, self.expected = source, key, value, expected
        self.problems: tuple[ConfigError, ...] = (self,)
        where = f"{source}: {cut(key, MAX_KEY_CHARS)}" if key else source
        super().__init__(f"{where}{'' if value is MISSING else ' = ' + shown(value)}: "
                         f"{cut(expected, MAX_EXPECTED_CHARS)}")

    def __reduce__(self):
        """Pickled as its problems (a worker pool sends errors between processes; the default would call
        `__init__` with the message alone and fail in the receiving process)."""
        return _unpickled, (self.source, self.key, self.value, self.expected,
                            None if self.problems == (self,) else list(self.problems))

    @classmethod
    def of(cls, problems: list["ConfigError"]) -> "ConfigError":
        """One error carrying several problems, a line each."""
        first = problems[0]
        error = cls(first.source, first.key, first.value, first.expected)
        error.problems = tuple(problems)
        error.args = ("\n".join(str(p) for p in problems),)
        return error


def display_path(path: str | os.PathLike[str]) -> str:
    """A path as a user would type it: relative to the working directory when it lies below it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _unpickled(source: str, key: str, value: Any, expected: str, problems: list[ConfigError] | None) -> ConfigError:
    return ConfigError(source, key, value, expected) if problems is None else ConfigError.of(problems)
