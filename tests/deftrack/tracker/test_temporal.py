"""Smoothing and appear/disappear events over a synthetic press sequence."""

from __future__ import annotations

import numpy as np
import pytest

from deftrack.synthetic.scene import SceneSpec, press_sequence, render
from deftrack.tracker.config import DetectionConfig, TrackerConfig
from deftrack.tracker.fitting import LineModel
from deftrack.tracker.temporal import EventHysteresis, LineSmoother
from deftrack.tracker.tracker import Tracker, track_frame

pytestmark = pytest.mark.timeout(60)


def test_hysteresis_ignores_flicker() -> None:
    h = EventHysteresis(appear_frames=2, disappear_frames=3)
    seen = [False, True, False, True, True, True, False, False, True, False, False, False, False]
    events = [(i, e) for i, f in enumerate(seen) for e in h.update(f)]
    assert events == [(4, "appeared"), (11, "disappeared")]
    assert not h.present


def test_smoother_averages_a_stable_line_and_restarts_on_a_jump() -> None:
    sm = LineSmoother(alpha=0.5, max_jump_px=5.0)
    t = np.arange(100.0, 110.0)
    line = lambda s0: LineModel("rows", t, np.full(10, s0), "line", 1, np.ones(10, bool), 0.0)  # noqa: E731
    assert np.allclose(sm.update(line(50.0)).s, 50.0)
    assert np.allclose(sm.update(line(52.0)).s, 51.0)
    assert np.allclose(sm.update(line(70.0)).s, 70.0)  # a jump: no averaging
    sm.reset()
    assert np.allclose(sm.update(line(52.0)).s, 52.0)


def test_press_sequence_events_and_depths() -> None:
    spec = SceneSpec(groove_angle_deg=12.0, groove_depth_m=0.008, seed=3)
    cfg = TrackerConfig(appear_frames=2, disappear_frames=3)
    tracker = Tracker(DetectionConfig(), cfg)
    results = []
    for r in press_sequence(spec, n_frames=14, absent_frames=3, press_frames=4, release_frame=9):
        res = tracker.track(r.frame)
        results.append((r, res))
    found = [res.found for _, res in results]
    # Groove depths: 0, 0, 0, 2, 4, 6, 8, 8, 8 mm, then released.
    assert found == [False] * 4 + [True] * 5 + [False] * 5
    events = [(i, e) for i, (_, res) in enumerate(results) for e in res.events]
    assert events == [(5, "appeared"), (11, "disappeared")]
    for r, res in results[4:9]:
        assert abs(float(np.median(res.deformation_m)) - r.truth.depth_m) < 0.0015
        assert [r.frame.index, r.frame.stamp_s] == [res.frame, res.stamp_s]


def test_smoothing_reduces_jitter_on_a_static_groove() -> None:
    spec = SceneSpec(groove_angle_deg=-8.0, groove_depth_m=0.004, seed=10)
    tracker = Tracker(DetectionConfig(), TrackerConfig(smoothing_alpha=0.3))
    raw_u, smooth_u = [], []
    truth = None
    for i in range(12):
        r = render(spec, index=i)
        truth = r.truth
        a = track_frame(r.frame, DetectionConfig(), TrackerConfig())
        b = tracker.track(r.frame)
        assert a.found and b.found
        v = 240.0
        raw_u.append(np.interp(v, a.line_px[:, 1], a.line_px[:, 0]))
        smooth_u.append(np.interp(v, b.line_px[:, 1], b.line_px[:, 0]))
    order = np.argsort(truth.bottom_px[:, 1])
    true_u = np.interp(240.0, truth.bottom_px[order, 1], truth.bottom_px[order, 0])
    assert np.std(smooth_u[4:]) < 0.6 * np.std(raw_u[4:])
    assert abs(np.mean(smooth_u) - true_u) < 0.5
