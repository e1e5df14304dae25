"""rig.beside.Beside: a function's result from a forked child equals the call's, its
exception is raised in the caller, a child killed before it answers has its work done in
the caller, and a cancelled child is stopped."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from rig.beside import Beside


def _solve(n: int, seed: int = 0) -> tuple[np.ndarray, int]:
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n)) + n * np.eye(n)
    return np.linalg.solve(A, np.ones(n)), os.getpid()


def _fails(what: str):
    raise ValueError(f"bad {what}")


def test_the_childs_result_is_the_calls():
    job = Beside(_solve, (50,), {"seed": 3})
    x, pid = job.result()
    ref, me = _solve(50, seed=3)
    assert np.array_equal(x, ref)
    assert (pid != me) == job.forked
    with pytest.raises(RuntimeError, match="once"):
        job.result()


def test_without_fork_it_runs_in_the_caller():
    job = Beside(_solve, (20,), fork=False)
    assert not job.forked
    assert job.result()[1] == os.getpid()


def test_the_childs_exception_is_raised_in_the_caller():
    with pytest.raises(ValueError, match="bad input"):
        Beside(_fails, ("input",)).result()


def test_a_killed_child_has_its_work_done_in_the_caller():
    job = Beside(time.sleep, (30,))
    if not job.forked:
        pytest.skip("no fork here")
    os.kill(job._proc.pid, signal.SIGKILL)
    t = time.perf_counter()
    job._fn = lambda: "done here"  # what the caller would compute (not another 30 s)
    assert job.result() == "done here"
    assert time.perf_counter() - t < 10


def test_cancel_stops_the_child():
    job = Beside(time.sleep, (30,))
    if not job.forked:
        pytest.skip("no fork here")
    t = time.perf_counter()
    job.cancel()
    assert not job._proc.is_alive() and time.perf_counter() - t < 10
