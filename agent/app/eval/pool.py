"""Views evaluated in this process (one worker) or in spawned worker processes, each set up once."""

from __future__ import annotations

import multiprocessing
from typing import Any, Callable, Iterable, Iterator


def evaluate(run: Callable[[Any], Any], tasks: Iterable[Any], workers: int, setup: Callable[..., None],
             setup_args: tuple) -> Iterator[Any]:
    """`run(task)` for every task: in order in this process for one worker, else as workers finish them (spawned,
    so a worker never inherits a half-built simulator). `setup(*setup_args)` prepares each worker."""
    if workers <= 1:
        setup(*setup_args)
        yield from map(run, tasks)
        return
    with multiprocessing.get_context("spawn").Pool(workers, initializer=setup, initargs=setup_args) as pool:
        yield from pool.imap_unordered(run, tasks)
