"""Over time: appear/disappear events with hysteresis, and smoothing of a stable line.

Events: the deformation *appears* after ``appear_frames`` consecutive frames with a detection and
*disappears* after ``disappear_frames`` consecutive frames without one; single-frame flickers raise no
event.

Smoothing: an exponential moving average of the line, sample by sample along the scan lines the
previous and the new line share (``s = alpha * s_new + (1 - alpha) * s_old``). It applies while the
shape is stable: same scan direction, same shape (line/curve), a mean move below ``max_jump_px`` and an
overlap of at least half the new line; otherwise it restarts from the new line.
"""

from __future__ import annotations

from dataclasses import replace

from deftrack.tracker import kernels
from deftrack.tracker.fitting import LineModel


class EventHysteresis:
    """Turns per-frame found/not-found into "appeared"/"disappeared" events."""

    def __init__(self, appear_frames: int, disappear_frames: int) -> None:
        self.appear_frames = appear_frames
        self.disappear_frames = disappear_frames
        self.reset()

    def reset(self) -> None:
        self.present = False
        self._streak = 0

    def update(self, found: bool) -> list[str]:
        if found != self.present:
            self._streak += 1
        else:
            self._streak = 0
        if not self.present and self._streak >= self.appear_frames:
            self.present, self._streak = True, 0
            return ["appeared"]
        if self.present and self._streak >= self.disappear_frames:
            self.present, self._streak = False, 0
            return ["disappeared"]
        return []


class LineSmoother:
    """EMA of a ``LineModel`` over frames (see the module docstring)."""

    def __init__(self, alpha: float, max_jump_px: float) -> None:
        self.alpha = alpha
        self.max_jump_px = max_jump_px
        self._last: LineModel | None = None

    def reset(self) -> None:
        self._last = None

    def update(self, model: LineModel) -> LineModel:
        prev = self._last
        out = model
        if prev is not None and prev.scan == model.scan and prev.shape == model.shape:
            # The scan lines both share (a line's t ascends), the mean move over them and the average, in
            # one compiled call.
            s, smoothed = kernels.smooth_line(kernels.float_vector(model.t), kernels.float_vector(model.s),
                                              kernels.float_vector(prev.t), kernels.float_vector(prev.s),
                                              float(self.alpha), float(self.max_jump_px))
            if smoothed:
                out = replace(model, s=s)
        self._last = out
        return out
