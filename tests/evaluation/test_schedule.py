"""The evaluation's list scheduler: priority order, jobs added by callbacks, slots kept full, errors surfaced."""
from __future__ import annotations

import concurrent.futures
import threading
import time

import pytest

from simdiff.evaluation.schedule import Schedule


def _done_now(fn):
    def submit(job):
        future = concurrent.futures.Future()
        try:
            future.set_result(fn(job))
        except Exception as exc:
            future.set_exception(exc)
        return future
    return submit


def test_one_slot_runs_the_highest_priority_ready_job_first_and_callbacks_may_add_jobs():
    ran, seen = [], []
    schedule = Schedule(_done_now(lambda job: ran.append(job) or job * 10), slots=1)
    schedule.add(1, (1.0, 5.0), seen.append)
    schedule.add(2, (1.0, 9.0), seen.append)  # same class, costlier: first
    schedule.add(3, (0.0, 99.0), seen.append)  # a lower class waits for every higher one
    schedule.add(4, (1.0, 5.0), lambda r: (seen.append(r), schedule.add(5, (2.0, 0.0), seen.append)))
    schedule.run()
    assert ran == [2, 1, 4, 5, 3]  # 5, added by 4's callback, outranks 3; ties in the order added (1 before 4)
    assert seen == [20, 10, 40, 50, 30] and len(schedule) == 0


def test_slots_are_kept_full_and_callbacks_run_in_the_calling_thread():
    caller = threading.get_ident()
    active, peak, lock = [0], [0], threading.Lock()

    def job(seconds):
        with lock:
            active[0] += 1
            peak[0] = max(peak[0], active[0])
        time.sleep(seconds)
        with lock:
            active[0] -= 1
        return threading.get_ident()

    threads = []
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        schedule = Schedule(lambda s: pool.submit(job, s), slots=2)
        for s in (0.05, 0.02, 0.02, 0.01, 0.01):
            schedule.add(s, (s,), lambda worker: threads.append((worker, threading.get_ident())))
        schedule.run()
    assert peak[0] == 2 and len(threads) == 5  # never more than the slots, even with a bigger pool
    assert all(here == caller and worker != caller for worker, here in threads)


def test_a_failing_job_stops_the_run_with_its_error():
    schedule = Schedule(_done_now(lambda job: 1 / job), slots=1)
    schedule.add(1, (1.0,), lambda r: None)
    schedule.add(0, (0.0,), lambda r: None)
    with pytest.raises(ZeroDivisionError):
        schedule.run()
    with pytest.raises(ValueError, match="slots"):
        Schedule(_done_now(lambda job: job), slots=0)
