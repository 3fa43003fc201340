"""SIGTERM and SIGHUP end a run like Ctrl-C does: the signal becomes an exception, so every `finally` (the agent's
safe stop, each driver's close) runs and the motors are commanded to zero before the process exits.

A `kill`, a systemd stop or a closed SSH session would otherwise end Python at once, with the last wheel command
still standing: a Create 2 has no watchdog and drives on. `deferred()` holds these signals back while the safe
stop itself runs, so a second Ctrl-C cannot cut it short.
"""

from __future__ import annotations

import contextlib
import signal
from typing import Iterator

HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Terminated(KeyboardInterrupt):
    """The process was asked to end by a signal; `exit_status` is the shell's 128 + signal number."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.exit_status = 128 + signum
        super().__init__(f"terminated by {signal.Signals(signum).name}")


def _raise_terminated(signum: int, _frame) -> None:
    raise Terminated(signum)


def install() -> None:
    """In this (main) thread: SIGTERM and SIGHUP raise `Terminated`, SIGINT raises KeyboardInterrupt even where
    the shell started us ignoring it (a background job). A SIGHUP ignored on purpose (`nohup`) stays ignored."""
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _raise_terminated)
    if signal.getsignal(signal.SIGHUP) is not signal.SIG_IGN:
        signal.signal(signal.SIGHUP, _raise_terminated)


def exit_status(exc: KeyboardInterrupt) -> int:
    return getattr(exc, "exit_status", 128 + signal.SIGINT)


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Block SIGINT, SIGTERM and SIGHUP inside the block; one that arrived meanwhile is delivered after it."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, HANDLED)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
