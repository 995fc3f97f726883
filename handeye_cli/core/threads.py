"""An ordered map over worker threads: the results in the items' order, progress as they finish.

The image detection and the board pose fits run in threads (OpenCV releases the GIL).
They need only this, so :mod:`concurrent.futures` is not used: loading it, and the
:mod:`logging` it imports, costs every command ~6 ms (benchmarks/RESULTS.md, issue 28).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.limits import is_whole_number

T = TypeVar("T")
R = TypeVar("R")


def worker_count(jobs: int | None, items: int) -> int:
    """The threads to run ``items`` on: ``jobs`` (None or 0: one per core), at least 1, at most ``items``.

    Raises
    ------
    UsageError
        ``jobs`` is not a whole number >= 0 (a negative count once ran one thread without a word).
    """
    if jobs is not None and (not is_whole_number(jobs) or jobs < 0):
        raise UsageError(f"{option('jobs', jobs)} is not a number of threads: give a whole number >= 0 "
                         "(0 or None: one per core)")
    return max(1, min(int(jobs or os.cpu_count() or 1), items))


def thread_map(fn: Callable[[T], R], items: Sequence[T], workers: int,
               done: Callable[[int], None] | None = None) -> list[R]:
    """``[fn(item) for item in items]``, computed by ``workers`` daemon threads.

    Parameters
    ----------
    fn : called once per item, in a worker thread.
    items : the items; a worker takes the next one not yet started.
    workers : threads (at least 1, at most one per item).
    done : called in the calling thread as ``done(n)`` for n = 1, 2, ... as items finish.

    Returns
    -------
    the results, in the order of ``items``.

    Raises
    ------
    BaseException
        The first exception ``fn`` raised: the items not started then are dropped. An
        interrupt of the calling thread (Ctrl-C) likewise drops the items not started
        and does not wait for the running ones.
    """
    n = len(items)
    if n == 0:
        return []
    results: list[R | None] = [None] * n
    cond = threading.Condition()
    next_item = finished = 0
    stop = False
    error: BaseException | None = None

    def work() -> None:
        nonlocal next_item, finished, stop, error
        while True:
            with cond:
                if stop or next_item >= n:
                    return
                k = next_item
                next_item += 1
            try:
                value = fn(items[k])
            except BaseException as err:  # handed to the calling thread, raised there
                with cond:
                    if error is None:
                        error = err
                    stop = True
                    cond.notify_all()
                return
            with cond:
                results[k] = value
                finished += 1
                cond.notify_all()

    for w in range(max(1, min(workers, n))):
        threading.Thread(target=work, name=f"handeye-worker-{w}", daemon=True).start()
    reported = 0
    try:
        while reported < n:
            with cond:
                while finished == reported and error is None:
                    cond.wait()
                if error is not None:
                    raise error
                now = finished
            if done is not None:
                for m in range(reported + 1, now + 1):
                    done(m)
            reported = now
    except BaseException:
        with cond:
            stop = True
        raise
    return results  # type: ignore[return-value]  # every item finished: no None is left
