"""The solve's workers: a forked child's result, exception and cancellation, and a solve whose leave-one-out
runs in forked processes giving exactly the figures of one run in this process alone."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from calibration.dataset import load_dataset
from calibration.solve import SolveOptions, forking, solve_dataset
from calibration.workers import Forked
from deftrack.core.errors import CalibrationError

pytestmark = pytest.mark.skipif(not Forked.available(), reason="the platform cannot fork")


def _child_pid_and(value: float) -> tuple[int, float]:
    return os.getpid(), value * 2.0


def _raises(message: str) -> None:
    raise CalibrationError(message)


def test_a_forked_result_is_computed_in_another_process_and_its_exception_raised_here() -> None:
    child = Forked(_child_pid_and, 1.25)
    pid, value = child.result()
    assert pid != os.getpid() and value == 2.5
    assert child.result() == (pid, 2.5)  # taken once, kept
    failing = Forked(_raises, "fold 3: singular")
    with pytest.raises(CalibrationError, match="fold 3: singular"):
        failing.result()


def test_a_cancelled_child_is_stopped_at_once() -> None:
    t0 = time.perf_counter()
    child = Forked(time.sleep, 30.0)
    child.cancel()
    assert time.perf_counter() - t0 < 5.0
    with pytest.raises(RuntimeError, match="cancelled"):
        child.result()


def test_forked_leave_one_out_equals_the_one_in_this_process(synthetic_sets) -> None:
    folder, _ = synthetic_sets["eye_to_hand"]
    dataset = load_dataset(folder)
    assert forking(SolveOptions(workers=2))
    forked = solve_dataset(dataset, SolveOptions(workers=2))
    alone = solve_dataset(dataset, SolveOptions(workers=1))
    assert forked.method == alone.method and forked.trusted == alone.trusted
    for name, m in alone.methods.items():
        f = forked.methods[name]
        assert (f.loo_per_sample_px is None) == (m.loo_per_sample_px is None), name
        if m.loo_per_sample_px is not None:
            assert np.array_equal(f.loo_per_sample_px, m.loo_per_sample_px), name
            assert f.loo_rms_px == m.loo_rms_px, name
        assert f.X is None or np.array_equal(f.X, m.X), name
