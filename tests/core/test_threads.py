"""core/threads.thread_map: results in the items' order, progress in the calling thread,
the first error raised there, and nothing new started after an error or an interrupt."""

from __future__ import annotations

import threading
import time

import pytest

from handeye_cli.core.threads import thread_map


def test_results_come_in_the_items_order_whatever_order_they_finish_in():
    delays = [0.03, 0.0, 0.02, 0.0, 0.01, 0.0]

    def slow_square(k: int) -> int:
        time.sleep(delays[k])
        return k * k

    assert thread_map(slow_square, range(6), workers=3) == [0, 1, 4, 9, 16, 25]
    assert thread_map(slow_square, [], workers=3) == []


def test_progress_counts_every_item_once_in_the_calling_thread():
    calls: list[tuple[int, bool]] = []
    thread_map(lambda k: k, list(range(20)), workers=4,
               done=lambda n: calls.append((n, threading.current_thread() is threading.main_thread())))
    assert calls == [(n, True) for n in range(1, 21)]


def test_no_more_threads_run_at_once_than_asked():
    running, most = 0, 0
    lock = threading.Lock()

    def work(_: int) -> None:
        nonlocal running, most
        with lock:
            running += 1
            most = max(most, running)
        time.sleep(0.005)
        with lock:
            running -= 1

    thread_map(work, range(30), workers=3)
    assert most == 3


def test_the_first_error_is_raised_and_the_items_not_started_are_dropped():
    started: list[int] = []

    def work(k: int) -> int:
        started.append(k)
        if k == 2:
            raise ValueError("image 2 is unreadable")
        time.sleep(0.01)
        return k

    with pytest.raises(ValueError, match="image 2 is unreadable"):
        thread_map(work, range(50), workers=2)
    time.sleep(0.05)  # the running items end; no new one starts
    assert len(started) < 10


def test_an_interrupt_in_the_calling_thread_does_not_wait_for_the_running_items():
    started: list[int] = []
    finished: list[int] = []
    release = threading.Event()

    def work(k: int) -> int:
        started.append(k)
        if k > 0:
            release.wait(timeout=10)  # held until the test lets go
        finished.append(k)
        return k

    def interrupt(n: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        thread_map(work, range(40), workers=2, done=interrupt)
    assert finished == [0]  # raised while item 1 was still running
    release.set()
    deadline = time.monotonic() + 10
    while len(finished) < len(started) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert set(started) <= {0, 1, 2}  # no item started after the interrupt but the one taken as it came
