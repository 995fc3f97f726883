"""core/threads.thread_map: results in the items' order, progress in the calling thread,
the first error raised there, and nothing new started after an error or an interrupt."""

from __future__ import annotations

import os
import threading
import time

import pytest

from handeye_cli.core.errors import UsageError
from handeye_cli.core.threads import thread_map, worker_count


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


def test_worker_count_takes_all_cores_for_none_or_zero_and_never_more_than_the_items():
    cores = os.cpu_count() or 1
    assert worker_count(None, 100) == min(cores, 100) and worker_count(0, 100) == min(cores, 100)
    assert worker_count(3, 2) == 2 and worker_count(1, 50) == 1 and worker_count(None, 0) == 1


@pytest.mark.parametrize("jobs", [-1, -2, 1.5, "2", True])
def test_a_thread_count_that_is_no_count_is_refused_naming_the_setting(jobs):
    # a negative count used to run one thread without a word (the command line refuses it itself)
    with pytest.raises(UsageError, match=r"`jobs(=.*)?` is not a number of threads"):
        worker_count(jobs, 10)


def test_the_detection_refuses_a_negative_thread_count(tmp_path):
    from handeye_cli.vision.detect import detect_images
    from handeye_cli.vision.targets.charuco import CharucoBoard, DictionarySpec

    board = CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100"))
    with pytest.raises(UsageError, match=r"`jobs=-2`"):
        detect_images([tmp_path / "a.png", tmp_path / "b.png"], board, jobs=-2)
