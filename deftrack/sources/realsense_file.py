"""Play back RealSense SDK recordings (``.bag`` from the Viewer and older SDKs, ``.db3`` from SDK >= 2.57)
with pyrealsense2, every frame, depth aligned to colour by ``rs.align``.

Non-real-time playback is switched on before the pipeline starts (on the resolved profile), otherwise
the first framesets are played in real time and dropped. The pipeline's framesets repeat the latest
frame of the other stream; each new frame goes once into the same timestamp pairing as the ROS bag
reader, and each pair becomes a frameset for ``rs.align`` (depth recorded registered already - same
intrinsics, identity extrinsics - is passed through as recorded). The end of the file is
``try_wait_for_frames`` returning False with the playback stopped. No SDK thread ever calls back into
Python (a callback that needs the GIL while the main thread sits in a blocking SDK call deadlocks).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from deftrack.errors import SourceError
from deftrack.frames import Intrinsics, RGBDFrame
from deftrack.sources.base import RGBDSource
from deftrack.sources.config import SourceConfig
from deftrack.sources.pairing import COLOR, DEPTH, Stamped, StreamPairer
from deftrack.sources.realsense_common import (
    COLOR_FORMATS,
    color_to_rgb,
    extrinsics_to_matrix,
    intrinsics_from_rs,
    stop_quietly,
)
from deftrack.sources.text import one_line

#: try_wait_for_frames timeout; the file has ended when it runs out and the playback says "stopped".
_POLL_MS = 50
_STALL_MS = 10000



class RealSenseFileSource(RGBDSource):
    """RGB-D frames of a RealSense SDK recording, played back by pyrealsense2."""

    def __init__(self, path: str | Path, config: SourceConfig | None = None) -> None:
        self.path = Path(path)
        self.name = str(self.path)
        self.config = config or SourceConfig()
        self._pipeline = None
        self._started = False
        self.color_intrinsics: Intrinsics | None = None
        self.depth_scale_m = 0.001
        #: depth is recorded registered to colour, so it is used as recorded, without rs.align.
        self.registered = False
        self._counts = {"frames": 0, "color_messages": 0, "depth_messages": 0}
        self._pairer: StreamPairer | None = None

    def _error(self, what: str) -> SourceError:
        return SourceError(f"{self.path}: {what}")

    def open(self) -> None:
        if self._pipeline is not None:
            return
        import pyrealsense2 as rs

        if not self.path.is_file():
            raise self._error("recording not found")
        if self.path.suffix.lower() not in (".bag", ".db3"):
            got = self.path.suffix or "no suffix"
            raise self._error(f"not a RealSense recording (expected .bag or .db3, got {got!r})")
        self._rs = rs
        pipeline = rs.pipeline()
        cfg = rs.config()
        try:
            cfg.enable_device_from_file(str(self.path), repeat_playback=False)
            profile = cfg.resolve(rs.pipeline_wrapper(pipeline))
        except RuntimeError as exc:
            raise self._error(f"cannot play back as a RealSense recording ({one_line(exc)})") from None
        self._select_streams(profile)
        profile.get_device().as_playback().set_real_time(False)
        try:
            started = pipeline.start(cfg)
        except RuntimeError as exc:
            raise self._error(f"cannot start playback ({one_line(exc)})") from None
        started.get_device().as_playback().set_real_time(False)
        self._pipeline = pipeline
        self._started = False
        self._align = rs.align(rs.stream.color)
        self._holder: list = []
        self._framesets = rs.frame_queue(1)
        # Called synchronously from invoke() on this thread.
        self._composer = rs.processing_block(
            lambda _frame, source: source.frame_ready(source.allocate_composite_frame(self._holder))
        )
        self._composer.start(self._framesets)

    def _select_streams(self, profile: object) -> None:
        rs = self._rs
        depth = color = None
        streams = profile.get_streams()
        listing = ", ".join(f"{p.stream_type().name} {p.format().name}" for p in streams) or "none"
        for prof in streams:
            if prof.stream_type() == rs.stream.depth and prof.format() == rs.format.z16 and depth is None:
                depth = prof
            elif prof.stream_type() == rs.stream.color and color is None:
                color = prof
        if depth is None:
            raise self._error(f"no Z16 depth stream in the recording (streams: {listing})")
        if color is None:
            raise self._error(f"no colour stream in the recording (streams: {listing})")
        self._color_format = color.format().name
        if self._color_format not in COLOR_FORMATS:
            raise self._error(
                f"colour format {self._color_format!r} is not supported, expected one of {', '.join(COLOR_FORMATS)}"
            )
        try:
            T_color_depth = extrinsics_to_matrix(depth.get_extrinsics_to(color))
        except RuntimeError:
            raise self._error("the recording holds no depth-to-colour extrinsics, so depth cannot be aligned") from None
        self.color_intrinsics = intrinsics_from_rs(color.as_video_stream_profile().get_intrinsics())
        depth_intrinsics = intrinsics_from_rs(depth.as_video_stream_profile().get_intrinsics())
        # Depth recorded registered already (same camera model, identity extrinsics): rs.align would
        # only blur it (its footprint rule takes the min over 2x2 pixels) and blank the last row/column.
        self.registered = depth_intrinsics == self.color_intrinsics and np.allclose(T_color_depth, np.eye(4), atol=1e-9)
        self.depth_scale_m = float(profile.get_device().first_depth_sensor().get_depth_scale())

    def _frameset(self, depth: object, color: object) -> object:
        self._holder[:] = [depth, color]
        self._composer.invoke(depth)
        fs = self._framesets.wait_for_frame(5000).as_frameset()
        self._holder.clear()
        return fs

    def _make_frame(self, color: Stamped, depth: Stamped, index: int) -> RGBDFrame:
        if self.registered:
            depth_frame, color_frame = depth.payload, color.payload
        else:
            aligned = self._align.process(self._frameset(depth.payload, color.payload))
            depth_frame, color_frame = aligned.get_depth_frame(), aligned.get_color_frame()
        if not depth_frame or not color_frame:
            raise self._error(f"alignment of the frame at {color.stamp_s:.6f} s produced no depth or colour")
        color_rgb = color_to_rgb(np.asanyarray(color_frame.get_data()), self._color_format)
        depth_img = np.array(np.asanyarray(depth_frame.get_data()), dtype=np.uint16, copy=True)
        return RGBDFrame(
            color_rgb=color_rgb, depth=depth_img, depth_scale_m=self.depth_scale_m,
            intrinsics=self.color_intrinsics, stamp_s=color.stamp_s, index=index, aligned=True,
            meta={
                "depth_stamp_s": depth.stamp_s, "color_frame_number": int(color.payload.get_frame_number()),
                "depth_frame_number": int(depth.payload.get_frame_number()), "source": self.name,
            },
        )

    def _new_frames(self) -> Iterator[tuple[int, object]]:
        """Each colour and depth frame of the file once, as (COLOR or DEPTH, frame), in playback order."""
        rs = self._rs
        last: dict[int, tuple[int, float]] = {}
        playback = self._pipeline.get_active_profile().get_device().as_playback()
        waited_ms = 0
        while True:
            try:
                ok, frameset = self._pipeline.try_wait_for_frames(_POLL_MS)
            except RuntimeError as exc:
                raise self._error(f"playback failed ({one_line(exc)})") from None
            if not ok:
                waited_ms += _POLL_MS
                if playback.current_status() == rs.playback_status.stopped:
                    return
                if waited_ms > _STALL_MS:
                    raise self._error(f"playback stalled: no frame within {_STALL_MS / 1000:.0f} s")
                continue
            waited_ms = 0
            batch = []
            for frame in frameset:
                stype = frame.get_profile().stream_type()
                stream = DEPTH if stype == rs.stream.depth else COLOR if stype == rs.stream.color else None
                if stream is None:
                    continue
                key = (int(frame.get_frame_number()), float(frame.get_timestamp()))
                if last.get(stream) != key:
                    last[stream] = key
                    batch.append((stream, frame))
            batch.sort(key=lambda sf: sf[1].get_timestamp())
            yield from batch

    def frames(self) -> Iterator[RGBDFrame]:
        if self._started:
            # A playback runs once; play the file again from the start.
            self.close()
        self.open()
        self._started = True
        pairer = self._pairer = StreamPairer(self.config.pair_tolerance_s)
        index = 0
        for stream, frame in self._new_frames():
            self._counts["color_messages" if stream == COLOR else "depth_messages"] += 1
            for c, d in pairer.push(stream, Stamped(frame.get_timestamp() / 1000.0, frame)):
                yield self._make_frame(c, d, index)
                index += 1
                self._counts["frames"] = index
        for c, d in pairer.finish():
            yield self._make_frame(c, d, index)
            index += 1
            self._counts["frames"] = index
        pairer.warn_if_lossy(self.name)

    def stats(self) -> dict:
        out = dict(self._counts)
        out["alignment"] = "recorded" if self.registered else "rs.align"
        out["unpaired_color"] = self._pairer.unpaired_color if self._pairer else 0
        out["unpaired_depth"] = self._pairer.unpaired_depth if self._pairer else 0
        return out

    def close(self) -> None:
        pipeline, self._pipeline = self._pipeline, None
        stop_quietly(pipeline, self.name)
        self._composer = self._framesets = self._align = None
        self._holder = []
        self._started = False
