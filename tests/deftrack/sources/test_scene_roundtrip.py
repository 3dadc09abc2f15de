"""Rendered sponge scenes through every writer and reader, unchanged."""

from __future__ import annotations

import pytest

from deftrack.sources.realsense_file import RealSenseFileSource
from deftrack.sources.rosbag_source import RosbagSource
from deftrack.synthetic import scene
from deftrack.synthetic.write_realsense import write_realsense_recording
from deftrack.synthetic.write_rosbag import write_ros1_bag, write_ros2_bag

pytestmark = pytest.mark.timeout(120)


def rendered_frames(n: int = 3) -> list:
    spec = scene.SceneSpec(width=160, height=120, groove="line", groove_angle_deg=15.0, noise=True,
                           hole_fraction=0.02, seed=11)
    return [scene.render(spec, i, stamp_s=2.0 + i / 15).frame for i in range(n)]


@pytest.mark.parametrize("kind", ["ros2_mcap", "ros1", "realsense_sdk", "realsense_rosbags"])
def test_rendered_scene_round_trip(tmp_path, same_frames, kind):
    frames = rendered_frames()
    assert any((f.depth == 0).any() for f in frames)  # holes survive as holes
    if kind == "ros2_mcap":
        write_ros2_bag(tmp_path / "bag", frames, storage="mcap")
        source = RosbagSource(tmp_path / "bag")
    elif kind == "ros1":
        write_ros1_bag(tmp_path / "r.bag", frames)
        source = RosbagSource(tmp_path / "r.bag")
    else:
        write_realsense_recording(tmp_path / "r.db3", frames)
        cls = RealSenseFileSource if kind == "realsense_sdk" else RosbagSource
        source = cls(tmp_path / "r.db3")
    with source:
        got = list(source)
    same_frames(got, frames, intrinsics_tol=1e-4 if kind.startswith("realsense") else 0.0)
    if kind in ("ros2_mcap", "ros1", "realsense_sdk"):
        assert got[0].intrinsics.model == frames[0].intrinsics.model == "none"
