"""Asking before the robot moves: only a typed 'yes' counts; no terminal (EOF) means no."""

from __future__ import annotations

from typing import Callable


def user_says_yes(ask: Callable[[str], str], prompt: str) -> bool:
    try:
        return ask(prompt).strip().lower() == "yes"
    except EOFError:
        return False
