"""The tracker against synthetic scenes with known geometry (ground truth from the renderer)."""

from __future__ import annotations

import numpy as np
import pytest

from deftrack.core.transforms import apply
from deftrack.synthetic.scene import Distractor, SceneSpec, render
from deftrack.tracker.config import DetectionConfig, TrackerConfig
from deftrack.tracker.detection import detect_object
from deftrack.tracker.paper import paper_line, paper_line_reference
from deftrack.tracker.tracker import track_frame
from tests.helpers import distance_to_polyline

pytestmark = pytest.mark.timeout(60)

DET = DetectionConfig()
SURFACE = TrackerConfig(mode="surface")
PAPER = TrackerConfig(mode="paper")


def _mean_px_error(res, truth) -> float:
    return float(distance_to_polyline(res.line_px, truth.bottom_px).mean())


def _assert_line_and_path_close(res, truth) -> None:
    """The done-when of the surface tracker: the line within 1.5 px on average and 4 px at its worst point
    from the true groove bottom in the image, and the surface path in the base frame within 1.5 mm on
    average and 3 mm at its worst point from the true top centreline."""
    err_px = distance_to_polyline(res.line_px, truth.bottom_px)
    assert err_px.mean() < 1.5 and err_px.max() <= 4.0, (err_px.mean(), err_px.max())
    path_base = apply(truth.T_base_camera, res.surface_camera_m)
    err_m = distance_to_polyline(path_base, truth.centreline_base_m)
    assert err_m.mean() <= 0.0015 and err_m.max() <= 0.003, (err_m.mean(), err_m.max())


def test_paper_mode_finds_a_vertical_groove_and_matches_the_loop_reference() -> None:
    r = render(SceneSpec(groove_offset_m=0.012, seed=4))
    res = track_frame(r.frame, DET, PAPER)
    assert res.found and res.mode == "paper" and res.shape == "line"
    assert res.surface_camera_m is None and res.normal_camera is None and res.max_deformation_m == 0.0
    true_u = float(np.median(r.truth.bottom_px[:, 0]))
    assert abs(float(res.line_px[0, 0]) - true_u) < 1.5
    assert np.all(res.line_px[:, 0] == res.line_px[0, 0])
    assert np.all(np.diff(res.line_px[:, 1]) == 1.0)  # one point per AOI row, ordered
    assert res.angle_deg == 0.0 and 0.5 < res.confidence <= 1.0

    det = detect_object(r.frame.color_rgb, r.frame.depth, DET)
    fast = paper_line(det.depth, det.aoi_mask, PAPER.bandwidth_px)
    ref = paper_line_reference(det.depth.tolist(), det.aoi_mask.tolist(), PAPER.bandwidth_px)
    np.testing.assert_array_equal(fast.rows, ref.rows)
    np.testing.assert_array_equal(fast.cols, ref.cols)
    assert (fast.column, fast.support) == (ref.column, ref.support)
    assert res.line_px[0, 0] == fast.column + det.bbox_px[0]


@pytest.mark.parametrize("seed", range(6))
def test_paper_vectorised_equals_reference_on_random_depth(seed: int) -> None:
    rng = np.random.default_rng(seed)
    depth = rng.integers(500, 520, size=(40, 57)).astype(np.uint16)  # many ties on purpose
    mask = rng.random((40, 57)) > 0.2
    mask[5] = False
    bw = int(rng.integers(0, 5))
    fast = paper_line(depth, mask, bw)
    ref = paper_line_reference(depth.tolist(), mask.tolist(), bw)
    np.testing.assert_array_equal(fast.cols, ref.cols)
    np.testing.assert_array_equal(fast.rows, ref.rows)
    assert 5 not in fast.rows
    assert (fast.column, fast.support) == (ref.column, ref.support)


@pytest.mark.parametrize("seed", range(6))
def test_paper_vectorised_equals_reference_when_the_bandwidth_exceeds_a_narrow_aoi(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    depth = rng.integers(0, 1000, size=(12, 9)).astype(np.uint16)
    mask = rng.random((12, 9)) > 0.3
    bw = int(rng.integers(5, 30))  # 2 * bw + 1 > 9 columns
    fast = paper_line(depth, mask, bw)
    ref = paper_line_reference(depth.tolist(), mask.tolist(), bw)
    assert (fast.column, fast.support) == (ref.column, ref.support)


@pytest.mark.parametrize("angle_deg", [-30.0, -15.0, 15.0, 30.0])
def test_surface_mode_finds_slanted_grooves(angle_deg: float) -> None:
    r = render(SceneSpec(groove_angle_deg=angle_deg, groove_offset_m=0.005, seed=11))
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    assert res.shape == "line"
    assert _mean_px_error(res, r.truth) < 1.5
    _assert_line_and_path_close(res, r.truth)
    assert abs(res.angle_deg - r.truth.image_angle_deg) < 1.5
    assert res.confidence > 0.8
    # At least one point per AOI row the line spans, ordered along it.
    assert np.all(np.diff(res.line_px[:, 1]) == 1.0)
    span = r.truth.bottom_px[:, 1].max() - r.truth.bottom_px[:, 1].min()
    assert res.line_px[-1, 1] - res.line_px[0, 1] > 0.85 * span


def test_surface_mode_scans_columns_for_a_near_horizontal_groove() -> None:
    r = render(SceneSpec(groove_angle_deg=75.0, seed=2))
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    assert np.all(np.diff(res.line_px[:, 0]) == 1.0)
    assert _mean_px_error(res, r.truth) < 1.5
    _assert_line_and_path_close(res, r.truth)
    assert abs(res.angle_deg - r.truth.image_angle_deg) < 2.0


@pytest.mark.parametrize("curvature", [5.0, -7.0])
def test_surface_mode_fits_a_curve(curvature: float) -> None:
    r = render(SceneSpec(groove="curve", groove_curvature_per_m=curvature, groove_angle_deg=10.0, seed=5))
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    assert res.shape == "curve"
    assert _mean_px_error(res, r.truth) < 1.5
    _assert_line_and_path_close(res, r.truth)
    line_only = track_frame(r.frame, DET, TrackerConfig(curve="never"))
    assert line_only.shape == "line"
    assert _mean_px_error(line_only, r.truth) > _mean_px_error(res, r.truth) + 0.5
    spline = track_frame(r.frame, DET, TrackerConfig(curve="spline"))
    assert spline.shape == "curve" and _mean_px_error(spline, r.truth) < 1.5
    _assert_line_and_path_close(spline, r.truth)


@pytest.mark.parametrize("seed", range(4))
def test_undeformed_sponge_reports_no_deformation(seed: int) -> None:
    spec = SceneSpec(groove="none", seed=seed, sponge_yaw_deg=[0.0, 12.0, -25.0, 40.0][seed],
                     camera_tilt_deg=[10.0, 15.0, 5.0, 20.0][seed], hole_fraction=0.01 * seed)
    res = track_frame(render(spec).frame, DET, SURFACE)
    assert not res.found
    assert "min_deformation_m" in res.reason
    assert res.max_deformation_m < SURFACE.min_deformation_m
    assert res.aoi_px is not None and res.line_px.shape == (0, 2)


@pytest.mark.parametrize(("size", "camera_height_m"), [((640, 480), 0.6), ((1280, 720), 0.36), ((848, 480), 0.7)])
def test_undeformed_sponge_with_distractors_and_holes_reports_nothing(size, camera_height_m) -> None:
    """A flat, undeformed sponge next to a white and a red box, 3 % of it without depth, three frames."""
    w, h = size
    for i in range(3):
        spec = SceneSpec(width=w, height=h, camera_height_m=camera_height_m, groove="none", hole_fraction=0.03,
                         sponge_yaw_deg=10.0 * i, seed=30 + i, distractors=(
                             Distractor((0.47, 0.13), (0.05, 0.04, 0.03)),
                             Distractor((0.36, -0.13), (0.06, 0.05, 0.05), yaw_deg=30.0, color_rgb=(200, 40, 40))))
        res = track_frame(render(spec, index=i).frame, DET, SURFACE)
        assert not res.found, (i, res.reason)
        assert res.surface_model == "plane", i
        assert res.max_deformation_m < SURFACE.min_deformation_m, i


def test_shallow_groove_below_threshold_is_not_reported() -> None:
    r = render(SceneSpec(groove_depth_m=0.002, seed=3))
    res = track_frame(r.frame, DET, SURFACE)
    assert not res.found and "min_deformation_m" in res.reason


def test_holes_and_distractors() -> None:
    spec = SceneSpec(groove_angle_deg=-20.0, hole_fraction=0.04, seed=8, distractors=(
        Distractor((0.47, 0.13), (0.05, 0.04, 0.03)),
        Distractor((0.36, -0.13), (0.06, 0.05, 0.05), yaw_deg=30.0, color_rgb=(200, 40, 40)),
    ))
    r = render(spec)
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    x, y, w, h = res.aoi_px
    tx, ty, tw, th = r.truth.sponge_bbox_px
    assert abs(x - tx) <= 6 and abs(y - ty) <= 6 and abs(w - tw) <= 10 and abs(h - th) <= 10
    assert _mean_px_error(res, r.truth) < 1.5
    _assert_line_and_path_close(res, r.truth)


def test_target_largest_or_nearest_the_centre() -> None:
    spec = SceneSpec(distractors=(Distractor((0.47, -0.2), (0.16, 0.1, 0.03)),), seed=1)
    r = render(spec)
    largest = detect_object(r.frame.color_rgb, r.frame.depth, DetectionConfig(target="largest"))
    central = detect_object(r.frame.color_rgb, r.frame.depth, DetectionConfig(target="center"))
    tx = r.truth.sponge_bbox_px[0]
    assert abs(central.bbox_px[0] - tx) <= 6
    assert largest.bbox_px[0] > tx + 100  # base -y is image right: the big box
    none = detect_object(r.frame.color_rgb, r.frame.depth, DetectionConfig(min_area_px=10**6))
    assert isinstance(none, str) and "no white object" in none


@pytest.mark.parametrize("size", [(640, 480), (848, 480), (1280, 720)])
def test_resolutions(size: tuple[int, int]) -> None:
    w, h = size
    r = render(SceneSpec(width=w, height=h, groove_angle_deg=25.0, seed=w))
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    assert _mean_px_error(res, r.truth) < 1.5
    _assert_line_and_path_close(res, r.truth)


def test_surface_points_normals_and_depths_against_truth() -> None:
    r = render(SceneSpec(width=848, height=480, groove_angle_deg=18.0, groove_depth_m=0.01, seed=21,
                         depth_scale_m=0.0001))
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    n = res.line_px.shape[0]
    for a in (res.depth_m, res.deformation_m):
        assert a.shape == (n,)
    for a in (res.line_camera_m, res.surface_camera_m, res.normal_camera):
        assert a.shape == (n, 3)
    truth = r.truth
    _assert_line_and_path_close(res, truth)
    # The line's rays meet the fitted top surface near the top centreline (parallax of a 10 mm groove).
    assert distance_to_polyline(res.surface_camera_m, truth.centreline_camera_m).max() < 0.0025
    # The measured line lies on the groove bottom.
    assert np.median(distance_to_polyline(res.line_camera_m, truth.bottom_camera_m)) < 0.0015
    np.testing.assert_allclose(res.line_camera_m[:, 2], res.depth_m)
    cos = res.normal_camera @ truth.top_normal_camera
    assert np.degrees(np.arccos(np.clip(cos.min(), -1, 1))) < 1.0
    assert np.all(res.normal_camera[:, 2] < 0)  # towards the camera
    assert abs(float(np.median(res.deformation_m)) - truth.depth_m) < 0.0015
    assert abs(res.max_deformation_m - truth.depth_m) < 0.002
    js = res.to_dict()
    assert js["found"] and len(js["surface_camera_m"]) == n and js["shape"] == "line"


def test_distorted_camera() -> None:
    from deftrack.core.frames import Intrinsics

    intr = Intrinsics(640, 480, 613.0, 613.0, 321.0, 238.0, "brown_conrady", (0.1, -0.2, 0.001, 0.0, 0.05))
    r = render(SceneSpec(intrinsics=intr, groove_angle_deg=-12.0, seed=9))
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    assert _mean_px_error(res, r.truth) < 1.5
    _assert_line_and_path_close(res, r.truth)
    assert distance_to_polyline(res.surface_camera_m, r.truth.centreline_camera_m).max() < 0.0025


def test_no_object_gives_a_reason() -> None:
    r = render(SceneSpec(seed=1))
    frame = r.frame
    frame.color_rgb[:] = 60
    res = track_frame(frame, DET, SURFACE)
    assert not res.found and res.aoi_px is None and "no white object" in res.reason


def test_unaligned_frame_is_refused_with_a_clear_error() -> None:
    from deftrack.core.errors import DeftrackError

    frame = render(SceneSpec(seed=1)).frame
    frame.aligned = False
    with pytest.raises(DeftrackError, match="aligned"):
        track_frame(frame, DET, SURFACE)


def test_tracker_reset_and_json_lines() -> None:
    import json

    from deftrack.tracker.tracker import Tracker

    tracker = Tracker(DET, TrackerConfig(appear_frames=1))
    frame = render(SceneSpec(seed=2)).frame
    first = tracker.track(frame)
    assert first.events == ["appeared"] and tracker.present
    assert tracker.track(frame).events == []
    tracker.reset()
    assert not tracker.present and tracker.track(frame).events == ["appeared"]
    line = json.dumps(first.to_dict())
    assert '"found": true' in line and set(first.timings_ms) >= {"detect", "surface", "maxima", "fit", "total"}


@pytest.mark.parametrize("angle_deg", [0.0, 25.0])
def test_groove_of_limited_length_is_followed_to_its_ends(angle_deg: float) -> None:
    r = render(SceneSpec(groove_length_m=0.06, groove_angle_deg=angle_deg, seed=3))
    res = track_frame(r.frame, DET, SURFACE)
    assert res.found, res.reason
    assert res.shape == "line"
    assert _mean_px_error(res, r.truth) < 1.5
    _assert_line_and_path_close(res, r.truth)
    # The ends: where the fading groove gets shallower than half of min_deformation_m, a few px short.
    ends = r.truth.bottom_px[[0, -1]]
    gaps = np.linalg.norm(res.line_px[[0, -1]][:, None, :] - ends[None, :, :], axis=-1).min(axis=1)
    assert np.all(gaps < 6.0)


def test_a_white_object_without_a_flat_top_is_not_a_surface() -> None:
    r = render(SceneSpec(seed=4))
    frame = r.frame
    rng = np.random.default_rng(0)
    x, y, w, h = r.truth.sponge_bbox_px
    frame.depth[y:y + h, x:x + w] = rng.integers(400, 700, size=(h, w)).astype(np.uint16)
    res = track_frame(frame, DET, SURFACE)
    assert not res.found and "not a surface" in res.reason


@pytest.mark.parametrize("seed", range(2))
def test_a_domed_top_is_not_a_deformation(seed: int) -> None:
    """A top that falls off by 3 mm towards its corners: the plane fit leaves the dome below
    min_deformation_m and only one-sided at the edges, while a groove is still found."""
    flat = render(SceneSpec(groove="none", sponge_top_sag_m=0.003, sponge_yaw_deg=15.0 * seed, seed=seed))
    res = track_frame(flat.frame, DET, SURFACE)
    assert not res.found, res.reason
    grooved = render(SceneSpec(groove_angle_deg=20.0, sponge_top_sag_m=0.003, sponge_yaw_deg=15.0 * seed,
                               seed=seed))
    res = track_frame(grooved.frame, DET, SURFACE)
    assert res.found, res.reason
    assert _mean_px_error(res, grooved.truth) < 1.5
    _assert_line_and_path_close(res, grooved.truth)
