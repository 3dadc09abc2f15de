"""From a tracked frame to a checked trajectory, and its execution: the library side of ``deftrack-guide``.

The chain: pick a frame (or average a few live frames) -> track -> the line on the object's surface in
the camera frame -> base frame with the hand-eye calibration -> cut/mark trajectory -> safety checks ->
(only with ``execute``) motion on the robot backend. Every run leaves a run record (JSON, written
atomically) in the runs folder, with its preview PNG, profile PNG and a JPEG of the frame next to it.

The at-a-glance plausibility checks run before the physics (reach, joints): an implausible plan (a
wrong calibration, a wrong frame) is refused at once and the expensive checks are listed as not run.
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calibration.calib_file import load_calibration, quality_summary, require_trusted
from deftrack import __version__
from deftrack.config import Config
from deftrack.core.atomic import write_json_atomic
from deftrack.core.errors import DeftrackError
from deftrack.core.frames import RGBDFrame
from deftrack.core.interrupts import deferred_interrupts, raise_if_interrupted
from deftrack.core.runs import default_runs_dir, new_record_path, writable_runs_dir
from deftrack.core.transforms import apply, invert
from deftrack.output.preview import PreviewData
from deftrack.output.run_files import jpeg_round_trip, preview_to_record, write_preview_files
from deftrack.sources.factory import is_live_spec, open_source
from deftrack.track import iter_tracked, no_frames_error
from deftrack.tracker import kernels as tracker_kernels
from deftrack.tracker.result import TrackResult
from robot import ik_kernels
from robot.arm_lock import controller_address
from robot.base import PathSegment
from robot.bench import default_cut
from robot.cell_geometry import object_box_from_points
from robot.collision import Clearance
from robot.factory import make_robot
from robot.kinematics import URKinematics
from robot.moves import JointMove
from robot.plan import executable_moves, move_json
from robot.plausibility import check_plausibility, tool_tilt_deg
from robot.safety import Check, cell_collision, check_trajectory, clearance_json
from robot.trajectory import build_trajectory

if TYPE_CHECKING:
    from robot.trajectory import Trajectory

log = logging.getLogger(__name__)


class Outcome(StrEnum):
    """How a run ended; the value is the string in ``--json`` and the run record."""

    PLANNED = "planned"  # not finished yet (the record of a run that failed before any decision)
    NOTHING_FOUND = "nothing_found"
    CHECKS_FAILED = "checks_failed"
    DRY_RUN = "dry_run"
    DONE = "done"
    STOPPED = "stopped"  # the motion stopped early (fault, protective stop, lost connection)
    INTERRUPTED = "interrupted"
    ERROR = "error"
    DECLINED = "declined"  # the operator did not confirm the motion at the prompt


#: The checks of :func:`robot.safety.check_trajectory` (reach and joints walk the whole path with IK: the
#: expensive ones), listed as not run when the plan is already implausible.
PHYSICS_CHECKS = ("workspace", "table", "speed", "acceleration", "path_length", "reach", "joint_limits",
                  "configuration", "joint_step", "start_distance", "collision")

#: Seconds between reads of the arm's pose while it moves (progress and the replay).
WATCH_PERIOD_S = 0.05


def backend_words(backend: str, host: str | None = None) -> str:
    """The backend as an operator reads it: ``simulated robot`` or ``UR arm at HOST``."""
    return "simulated robot" if backend == "sim" else f"UR arm at {host}"


@dataclass
class GuideHooks:
    """What a caller (the command line) sees and decides during a run; every field is optional.

    confirm  : ``confirm(run) -> bool`` after the plan passed its checks, before the first motion (the
               command line prints the plan there and asks the operator); False: nothing moves.
    progress : ``progress(k, n)`` while the arm moves: waypoint k (1-based) of n reached.
    replay   : a :class:`deftrack.output.replay.Replay` the run logs its frame, plan and motion into.
    confirmed_by : how the motion was confirmed, for the record ("--yes", "operator at the terminal").
    preview_before_motion : write the preview before ``confirm`` (for an operator to look at; automation
               with nothing to look at leaves it to the end, off the frame-to-command path).
    run      : set by :func:`run_guide` when the run starts (so the caller can report an interrupted run).
    """

    confirm: Callable[[GuideRun], bool] | None = None
    progress: Callable[[int, int], None] | None = None
    replay: object | None = None
    confirmed_by: str = "not asked (library call)"
    preview_before_motion: bool = True
    run: GuideRun | None = None


@dataclass
class GuideRun:
    """Everything one ``deftrack-guide`` run decided and did (the run record)."""

    source: str
    task: str
    frame: int = -1
    stamp_s: float = 0.0
    result: TrackResult | None = None
    T_base_camera: np.ndarray | None = None
    path_base_m: np.ndarray | None = None
    normals_base: np.ndarray | None = None
    trajectory: Trajectory | None = None
    checks: list[Check] = field(default_factory=list)
    #: Per move, its closest approach to the cell, the object or the arm itself (the collision check's).
    clearances: list[Clearance] = field(default_factory=list)
    #: The moves exactly as the checks checked them: what ``execute`` sends, nothing else.
    moves: list[PathSegment | JointMove] = field(default_factory=list, repr=False)
    kin: URKinematics | None = field(default=None, repr=False)
    #: The object's box (min (3,), max (3,), base frame, metres) the collision check kept the arm out of.
    object_box_m: tuple[np.ndarray, np.ndarray] | None = None
    executed: bool = False
    outcome: Outcome = Outcome.PLANNED
    ok: bool = False
    message: str = ""
    timings_ms: dict[str, float] = field(default_factory=dict)
    record_path: str = ""
    not_run: list[str] = field(default_factory=list)  # checks skipped because the plan is implausible
    not_run_reason: str = ""
    untrusted_overridden: list[str] = field(default_factory=list)  # reasons of an untrusted calibration used anyway
    calibration_quality: str = ""
    backend: str = ""
    host: str | None = None
    robot_model: str = ""
    controller: dict = field(default_factory=dict)  # the controller's version/serial, when it reports them
    files: dict[str, str] = field(default_factory=dict)  # preview, profile, frame (next to the record)
    confirmed_by: str = ""
    waypoint_reached: int = 0  # the last waypoint the arm was seen at (1-based; 0: none yet)
    frame_data: RGBDFrame | None = field(default=None, repr=False)

    def poses_json(self) -> list[dict]:
        """``[{"name", "pose": [x, y, z, rx, ry, rz]}]`` (m, rad, base frame) in motion order."""
        if self.trajectory is None:
            return []
        return [{"name": p["name"], "pose": [round(v, 6) for v in p["pose"]]} for p in self.trajectory.pose_vectors()]

    def _check_json(self, c: Check) -> dict:
        d = {"name": c.name, "ok": bool(c.ok), "detail": c.detail}
        if c.name == "collision":
            d["clearances"] = [clearance_json(x) for x in self.clearances]
        return d

    def moves_json(self) -> list[dict]:
        """The moves sent (or, in a dry run, that would be), each with its kind, targets and the minimum
        clearance the collision check found along it (``clearance_m``, ``closest``), to the cell alone
        (``cell_clearance_m``, ``cell_closest``: table, camera, object, obstacles) and between the arm's own
        parts alone (``self_clearance_m``, ``self_closest``); the checked moves and the moves sent are the
        same list in the same order."""
        if not self.moves or self.kin is None:
            return []
        docs = [move_json(m, self.kin) for m in self.moves]
        def kind(c: Clearance | None, key: str) -> dict:
            return ({f"{key}_clearance_m": round(float(c.clearance_m), 5), f"{key}_closest": c.describe()}
                    if c is not None else {f"{key}_clearance_m": None, f"{key}_closest": ""})

        checked = [{"clearance_m": round(float(c.clearance_m), 5), "closest": c.describe(), "checked_move": c.move,
                    **kind(c.to_cell, "cell"), **kind(c.to_self, "self")} for c in self.clearances]
        if len(checked) != len(docs):
            checked = [{"clearance_m": None, "closest": "", "checked_move": "", **kind(None, "cell"),
                        **kind(None, "self")}] * len(docs)
        return [{**d, **c, "sent": bool(self.executed)} for d, c in zip(docs, checked, strict=True)]

    def to_dict(self) -> dict:
        """The ``--json`` object: poses and ``path_base_m`` in the base frame (m, UR rotation vectors in rad)."""
        return {
            "frame": int(self.frame),
            "stamp_s": float(self.stamp_s),
            "source": self.source,
            "task": self.task,
            "found": bool(self.result.found) if self.result is not None else False,
            "poses": self.poses_json(),
            "path_base_m": None if self.path_base_m is None else np.round(self.path_base_m, 6).tolist(),
            "checks": [self._check_json(c) for c in self.checks]
            + [{"name": n, "ok": None, "not_run": True, "detail": f"not run: {self.not_run_reason}"}
               for n in self.not_run],
            "moves": self.moves_json(),
            "object_box_m": None if self.object_box_m is None else [np.round(v, 5).tolist() for v in self.object_box_m],
            "executed": bool(self.executed),
            "outcome": self.outcome.value,
            "ok": bool(self.ok),
            "message": self.message,
            "robot": {"backend": self.backend, "driven": backend_words(self.backend, self.host) if self.backend else "",
                      "host": self.host, "model": self.robot_model, "controller": self.controller},
            "files": dict(self.files),
            "calibration_quality": self.calibration_quality,
            "untrusted_reasons_overridden": list(self.untrusted_overridden),
        }


def average_frames(frames: list[RGBDFrame]) -> RGBDFrame:
    """One frame from several of a still scene: the median of the valid depth per pixel (0 where fewer
    than half the frames have depth), the newest colour. Cuts D415 noise by about sqrt(n)."""
    if len(frames) == 1:
        return frames[0]
    stack = np.stack([f.depth for f in frames]).astype(np.float32)
    valid = stack > 0
    stack[~valid] = np.nan
    with np.errstate(all="ignore"):
        med = np.nanmedian(stack, axis=0)
    enough = valid.sum(axis=0) * 2 >= len(frames)
    depth = np.where(enough & np.isfinite(med), np.round(med), 0).astype(np.uint16)
    last = frames[-1]
    return RGBDFrame(last.color_rgb, depth, last.depth_scale_m, last.intrinsics, last.stamp_s, last.index,
                     last.aligned, {**last.meta, "averaged_frames": len(frames)})


def select_frame(source_spec: str, config: Config, frame: str | int = "last", reader: str = "auto"
                 ) -> tuple[RGBDFrame, TrackResult, str]:
    """Track the source up to the chosen frame (so temporal smoothing applies) and return that frame,
    its result and the source's name. A live camera averages ``guide.live_average_frames`` frames."""

    live = is_live_spec(source_spec)
    chosen: tuple[RGBDFrame, TrackResult] | None = None
    # Ctrl-C is acted on between frames, never inside the camera SDK (nothing moves yet).
    with deferred_interrupts(), open_source(source_spec, config, reader=reader) as source:
        name = source.name or source_spec
        if live:
            frames = []
            for f in source.frames():
                frames.append(f)
                if len(frames) >= config.guide.live_average_frames:
                    break
            chosen = next(iter_tracked(iter([average_frames(frames)]), config))
        else:
            for f, r in iter_tracked(source.frames(), config):
                chosen = (f, r)
                if frame != "last" and f.index >= int(frame):
                    break
                raise_if_interrupted()
    if chosen is None:
        raise no_frames_error(name, source.stats(), config)
    if frame != "last" and not live and chosen[0].index != int(frame):
        raise DeftrackError(f"--frame {frame}: the source has frames 0..{chosen[0].index} only")
    return chosen[0], chosen[1], name


def line_in_base(result: TrackResult, T_base_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) the deformation line on the object's fitted surface and (N, 3) unit normals out of the
    object, both in the base frame, metres (``surface`` mode results only)."""
    if result.surface_camera_m is None or result.normal_camera is None:
        raise DeftrackError(f"frame {result.frame}: the tracker result has no fitted surface to place the tool on")
    return apply(T_base_camera, result.surface_camera_m), result.normal_camera @ T_base_camera[:3, :3].T


def resolve_camera_pose(calib, T_base_tcp_now: np.ndarray, T_flange_tcp: np.ndarray,
                        T_base_flange_capture: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) ``T_base_camera`` for the frame: fixed (eye-to-hand), or from the flange pose at capture
    (eye-in-hand: ``T_base_flange_capture``, by default the flange pose now, from ``T_base_tcp_now``)."""
    if calib.setup != "eye_in_hand":
        return calib.T_base_camera()
    # The camera rides on the flange: its pose in base is the flange pose at capture time, which is the
    # pose now as long as the arm has not moved since the frame was taken.
    if T_base_flange_capture is None:
        T_base_flange_capture = T_base_tcp_now @ invert(T_flange_tcp)
    return calib.T_base_camera(T_base_flange_capture)


def top_face_check(run: GuideRun) -> Check:
    """``on_top_face``: every point of ``run.path_base_m`` lies on the object's top face, at least the
    tracker's edge margin inside its outline and on the fitted surface (never on a side, the table or a
    neighbouring object); the failure names the first point that is not."""
    face = getattr(run.result, "top_face", None)
    if face is None or run.path_base_m is None or run.T_base_camera is None:
        return Check("on_top_face", False, "the tracker result has no top face to check the path against")
    inside = face.contains_base(run.path_base_m, run.T_base_camera)
    if inside.all():
        return Check("on_top_face", True, f"all {len(inside)} path points on the top face, at least "
                                          f"{face.edge_margin_m * 1000:.0f} mm inside its edge")
    i = int(np.flatnonzero(~inside)[0])
    p_mm = np.round(np.asarray(run.path_base_m[i]) * 1000, 1).tolist()
    return Check("on_top_face", False, f"path point {i} at {p_mm} mm (base) is not on the object's top face "
                                       f"({int((~inside).sum())} of {len(inside)} points off it)")


def object_box_base(result: TrackResult, T_base_camera: np.ndarray, path_base_m: np.ndarray | None,
                    table_z_m: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(min (3,), max (3,)) of the tracked object in the base frame, metres: the footprint of its top face's
    outline (and the path on it), from the table up to the highest of them; None without a top face."""
    face = getattr(result, "top_face", None)
    if face is None:
        return None
    points = [apply(T_base_camera, face.outline_camera_m())]
    if path_base_m is not None:
        points.append(np.asarray(path_base_m, dtype=float).reshape(-1, 3))
    return object_box_from_points(np.vstack(points), table_z_m)


def plan_and_check(run: GuideRun, config: Config, q_current: np.ndarray, T_flange_tcp: np.ndarray,
                   T_flange_camera: np.ndarray | None = None) -> bool:
    """Build the trajectory from ``run.path_base_m``, check it and turn it into the moves to send; fills
    ``run.trajectory``, ``run.checks``, ``run.clearances`` and ``run.moves``.

    The cell the collision check sees: the table, ``safety.obstacles``, the tracked object's box
    (:func:`object_box_base`) and the camera: eye-to-hand at ``run.T_base_camera`` (with its stand,
    ``safety.camera_mount_xy_m``), or eye-in-hand on the flange at ``T_flange_camera`` (4, 4) when given.
    The plausibility checks (:func:`robot.plausibility.check_plausibility`) run first; when one fails,
    the physics checks (:data:`PHYSICS_CHECKS`) are not run and are listed in ``run.not_run``.
    Returns whether every check passed; if not, the run's outcome is ``checks_failed``, naming them.
    Timings: ``plan_ms`` (the trajectory), ``checks_ms`` (all checks), ``moves_ms`` (the moves to send).
    """

    t0 = time.perf_counter()
    run.trajectory = build_trajectory(run.path_base_m, run.normals_base, config.trajectory, task=run.task)
    run.timings_ms["plan_ms"] = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    run.checks = [*check_plausibility(run.trajectory, config.safety, run.T_base_camera), top_face_check(run)]
    implausible = [c for c in run.checks if not c.ok]
    if implausible:
        run.not_run = list(PHYSICS_CHECKS)
        run.not_run_reason = f"the plan is implausible ({', '.join(c.name for c in implausible)})"
    else:
        kin = kinematics(config.robot.model, T_flange_tcp)
        run.object_box_m = object_box_base(run.result, run.T_base_camera, run.path_base_m, config.safety.table_z_m)
        camera = ({"T_flange_camera": T_flange_camera} if T_flange_camera is not None
                  else {"T_base_camera": run.T_base_camera})
        report = check_trajectory(run.trajectory, kin, config.safety, config.trajectory, q_current,
                                  object_box_m=run.object_box_m, **camera)
        run.checks.extend(report.checks)
        run.clearances = list(report.clearances)
        for name, ms in report.timings_ms.items():
            run.timings_ms[f"{name}_ms"] = ms
    run.timings_ms["checks_ms"] = (time.perf_counter() - t0) * 1e3
    failed = [c for c in run.checks if not c.ok]
    if not failed:
        t0 = time.perf_counter()
        run.moves = executable_moves(run.trajectory, report, config.trajectory, kin)
        run.timings_ms["moves_ms"] = (time.perf_counter() - t0) * 1e3
        run.kin = kin
    if failed:
        run.outcome = Outcome.CHECKS_FAILED
        what = "the plan is implausible" if implausible else "safety checks failed"
        run.message = (f"{what}, nothing moved: {', '.join(c.name for c in failed)} "
                       f"(first: {failed[0].detail.split('; ')[0]})")
    return not failed


def controller_reported(robot) -> dict:
    """The controller's ``version``, ``serial`` and ``controller_model`` as the connected ``robot`` reports
    them (those it reports; empty for a backend that reports none), for the run record."""
    info = getattr(robot, "info", None)
    if not callable(info):
        return {}
    reported = dict(info() or {})
    return {k: reported[k] for k in ("version", "serial", "controller_model") if reported.get(k) is not None}


def plan_for_frame(run: GuideRun, config: Config, calib, robot, T_flange_tcp: np.ndarray,
                   T_base_flange_capture: np.ndarray | None = None, replay=None) -> bool:
    """Everything between the tracked frame in memory (``run.result``, ``run.frame_data``) and the first
    motion command that needs the frame: the joints and TCP now from the connected ``robot``, the camera
    pose (:func:`resolve_camera_pose`), the line in the base frame (:func:`line_in_base`) and
    :func:`plan_and_check`, with the frame, camera and plan logged into ``replay`` when given.

    Returns whether the plan passed every check; with nothing found in the frame the outcome is
    ``nothing_found`` and nothing is planned. ``deftrack.bench.guide`` times this same function.
    """
    f, result = run.frame_data, run.result
    q_current = robot.get_joints()
    run.T_base_camera = resolve_camera_pose(calib, robot.get_tcp_pose(), T_flange_tcp, T_base_flange_capture)
    if replay is not None:
        replay.log_camera(f.intrinsics, run.T_base_camera)
        replay.log_frame(f, result)
    if not result.found:
        run.outcome, run.message = Outcome.NOTHING_FOUND, (
            f"no deformation found in frame {run.frame}"
            + (f" ({result.reason})" if result.reason else "")
            + "; nothing moves"
        )
        return False
    run.path_base_m, run.normals_base = line_in_base(result, run.T_base_camera)
    passed = plan_and_check(run, config, q_current, T_flange_tcp,
                            T_flange_camera=calib.T if calib.setup == "eye_in_hand" else None)
    if replay is not None:
        replay.log_plan(run.trajectory.poses, run.path_base_m, run.checks)
    return passed


_KINEMATICS: dict[tuple[str, bytes], URKinematics] = {}


def kinematics(model: str, T_flange_tcp: np.ndarray) -> URKinematics:
    """The arm's kinematics for ``model`` with the TCP ``T_flange_tcp`` (4, 4), built once per process and
    kept (building the Pinocchio model is a few milliseconds on the frame-to-command path)."""
    key = (model, np.asarray(T_flange_tcp, dtype=float).tobytes())
    kin = _KINEMATICS.get(key)
    if kin is None:
        kin = _KINEMATICS[key] = URKinematics(model, T_flange_tcp)
    return kin


def prepare_cell(config: Config, calib, T_flange_tcp: np.ndarray) -> None:
    """Build the cell's collision model before the frame (the arm, the tool, the table, the calibrated
    camera, the obstacles; the object's box is set on it per frame) and run the checks once on a
    stand-in cut, so that the checks after the frame only measure: building the model takes tens of
    milliseconds, and a process's first check pays for its first calls into numpy and Pinocchio and for
    loading the compiled kinematics kernels (:func:`robot.ik_kernels.warm_up`). The tracker's kernels are
    loaded here too (:func:`deftrack.tracker.kernels.warm_up`, about 1.8 s in a fresh process): a live
    camera's tracker is built at its first frame, which would otherwise pay for them."""
    ik_kernels.warm_up()
    tracker_kernels.warm_up()
    kin = kinematics(config.robot.model, T_flange_tcp)
    z = config.safety.table_z_m
    placeholder = (np.array([0.40, -0.05, z]), np.array([0.50, 0.05, z + 0.04]))
    camera = ({"T_flange_camera": calib.T} if calib.setup == "eye_in_hand"
              else {"T_base_camera": calib.T_base_camera()})
    cell_collision(kin, config.safety, object_box_m=placeholder, **camera)
    try:
        traj = default_cut(config.trajectory)
        check_trajectory(traj, kin, config.safety, config.trajectory, np.array(config.robot.sim_start_joints),
                         object_box_m=placeholder, **camera)
    except DeftrackError as exc:  # a stand-in only: whatever it finds is no finding about the run
        log.debug("stand-in check: %s", exc)


class _MotionWatch:
    """Reads the arm's pose every :data:`WATCH_PERIOD_S` while it moves (on its own thread): the waypoint
    it reached, for ``progress(k, n)``, and the TCP and joints for a replay."""

    def __init__(self, run: GuideRun, robot, progress, replay) -> None:
        self.run, self.robot, self.progress, self.replay = run, robot, progress, replay
        self.P = np.array([T[:3, 3] for T in run.trajectory.matrices])
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="deftrack-motion-watch", daemon=True)
        self._t0 = time.monotonic()

    def update(self, T_base_tcp: np.ndarray) -> None:
        """Advance the waypoint reached to the nearest one within the next few (monotonic along the path)."""
        k = self.run.waypoint_reached
        window = self.P[max(k - 1, 0): k + 4]
        if not len(window):
            return
        d = np.linalg.norm(window - T_base_tcp[:3, 3], axis=1)
        j = max(k - 1, 0) + int(np.argmin(d))
        if d.min() < 0.002 and j + 1 > k:
            self.run.waypoint_reached = j + 1
            if self.progress is not None:
                self.progress(j + 1, len(self.P))

    def _loop(self) -> None:
        while not self._stop.wait(WATCH_PERIOD_S):
            try:
                T = self.robot.get_tcp_pose()
                q = self.robot.get_joints() if self.replay is not None else None
            except Exception:  # noqa: BLE001 - a lost link is the motion's to report, not the watcher's
                return
            self.update(T)
            if self.replay is not None:
                self.replay.log_robot(time.monotonic() - self._t0, T, q)

    def __enter__(self) -> _MotionWatch:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)


def _where_stopped(run: GuideRun, robot) -> str:
    """Where the arm is now, in words: the TCP in the base frame (mm) and the waypoint it had reached."""
    n = len(run.trajectory.poses) if run.trajectory is not None else 0
    try:
        x, y, z = robot.get_tcp_pose()[:3, 3] * 1000
    except Exception:  # noqa: BLE001 - the pose cannot be read (lost link): say so rather than fail
        return "its position could not be read"
    return (f"at tool tip x {x:.1f}, y {y:.1f}, z {z:.1f} mm (robot base frame), "
            f"after waypoint {run.waypoint_reached} of {n}")


def execute_trajectory(run: GuideRun, robot, T_flange_tcp: np.ndarray, hooks: GuideHooks | None = None) -> None:
    """Drive the checked moves ``run.moves`` (see :func:`plan_and_check`: the joint or linear approach, the
    plunge, the cut, the retreat and the return home, exactly as checked) on ``robot``; sets the outcome
    (done, stopped, interrupted).

    With ``hooks.progress`` or ``hooks.replay`` the arm's pose is read while it moves. On Ctrl-C the arm is
    stopped, the message says where it stopped, and the KeyboardInterrupt propagates.
    """
    hooks = hooks or GuideHooks()
    if not run.moves:
        raise DeftrackError("nothing to execute: the trajectory has no checked moves (plan_and_check first)")
    run.executed = True
    robot.set_tcp(T_flange_tcp)
    watch = _MotionWatch(run, robot, hooks.progress, hooks.replay)
    watching = hooks.progress is not None or hooks.replay is not None
    try:
        if watching:
            with watch:
                move = robot.move_path(run.moves)
        else:
            move = robot.move_path(run.moves)
    except KeyboardInterrupt:
        robot.stop()
        run.outcome = Outcome.INTERRUPTED
        run.message = f"interrupted (Ctrl-C): the arm was stopped {_where_stopped(run, robot)}"
        raise
    run.timings_ms["motion_ms"] = move.duration_s * 1e3
    n = len(run.trajectory.poses)
    run.waypoint_reached = max(run.waypoint_reached, min(int(move.waypoints_done), n))
    _replay_sim_motion(hooks.replay, robot)
    if move.ok:
        run.outcome, run.ok = Outcome.DONE, True
        run.message = f"{run.task} executed: {move.waypoints_done} waypoints"
    else:
        run.outcome = Outcome.STOPPED
        run.message = f"motion stopped: {move.reason or 'unknown reason'}; the arm stopped {_where_stopped(run, robot)}"


def _replay_sim_motion(replay, robot, max_rows: int = 600) -> None:
    """The simulated arm runs faster than real time, so its motion is logged from its own record of it
    (at most ``max_rows`` samples, evenly spaced) rather than read while it moves."""
    traj = getattr(robot, "trajectory", None)
    if replay is None or traj is None or not hasattr(traj, "T_base_tcp") or not len(traj.t_s):
        return
    for k in np.unique(np.linspace(0, len(traj.t_s) - 1, min(max_rows, len(traj.t_s))).astype(int)):
        replay.log_robot(float(traj.t_s[k] - traj.t_s[0]), traj.T_base_tcp[k], traj.q[k])


def runs_folder(config: Config, runs_dir: str | Path | None) -> Path:
    """The folder for run records, absolute: ``runs_dir`` (the command line's, relative to the current
    folder), else ``guide.runs_dir`` (:func:`deftrack.config.load_config` resolved it against its file's
    folder), else the user's data folder (:func:`deftrack.core.runs.default_runs_dir`); proven writable now
    (:func:`deftrack.core.runs.writable_runs_dir`)."""
    return writable_runs_dir(runs_dir if runs_dir is not None else (config.guide.runs_dir or default_runs_dir()))


def effective_config(config: Config, task: str | None, robot_backend: str | None, host: str | None) -> Config:
    """A copy of ``config`` with the command line's overrides in it: what the run actually uses and records."""
    cfg = copy.deepcopy(config)
    if task is not None:
        cfg.trajectory.task = task
    if robot_backend is not None:
        cfg.robot.backend = robot_backend
    if host is not None:
        cfg.robot.host = host
    return cfg


def preview_data(run: GuideRun, config: Config, image_rgb: np.ndarray) -> PreviewData | None:
    """What the preview of ``run`` is drawn from (None before the frame and the camera pose are known)."""
    if run.frame_data is None or run.T_base_camera is None or run.result is None:
        return None
    executed = run.executed or run.outcome in (Outcome.DONE, Outcome.STOPPED)
    backend = backend_words(run.backend, run.host)
    failures = [f"{c.name}: {c.detail.split('; ')[0]}" for c in run.checks if not c.ok]
    return PreviewData(
        image_rgb=image_rgb, intrinsics=run.frame_data.intrinsics, T_base_camera=run.T_base_camera,
        line_px=np.asarray(run.result.line_px, dtype=float).reshape(-1, 2) if run.result.found else np.zeros((0, 2)),
        poses=list(run.trajectory.poses) if run.trajectory is not None else [],
        depth_m=float(run.trajectory.depth_m) if run.trajectory is not None else 0.0, task=run.task,
        aoi_px=None if run.result.aoi_px is None else tuple(int(v) for v in run.result.aoi_px),
        backend=backend if executed else (f"{backend}, about to move: waiting for confirmation"
                                          if run.outcome == Outcome.PLANNED else f"dry run ({backend} not moved)"),
        outcome=run.outcome.value,
        failures=failures,
    )


def profile_along_path(run: GuideRun) -> tuple[np.ndarray, np.ndarray] | None:
    """(distance along the path from its start (N,), depth of the deformation below the surface (N,)),
    metres, or None without a path."""
    r = run.result
    if run.path_base_m is None or r is None or r.deformation_m is None or len(r.deformation_m) != len(run.path_base_m):
        return None
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(run.path_base_m, axis=0), axis=1))])
    return s, np.asarray(r.deformation_m, dtype=float)


def write_preview(run: GuideRun, config: Config) -> dict | None:
    """Draw and write the preview (and profile, and the frame's JPEG) next to the run record; returns the
    record's ``preview`` section, or None when there is nothing to draw yet."""
    if run.frame_data is None or not run.record_path:
        return None
    jpeg, decoded = jpeg_round_trip(run.frame_data.color_rgb)
    data = preview_data(run, config, decoded)
    if data is None:
        return None
    run.files.update(write_preview_files(run.record_path, data, jpeg, profile_along_path(run)))
    return preview_to_record(data, run.files["frame"])


def run_guide(
    source_spec: str,
    config: Config,
    calibration_path: str | Path,
    task: str | None = None,
    frame: str | int = "last",
    execute: bool = False,
    robot_backend: str | None = None,
    host: str | None = None,
    reader: str = "auto",
    runs_dir: str | Path | None = None,
    robot_factory=None,
    T_base_flange_capture: np.ndarray | None = None,
    hooks: GuideHooks | None = None,
    allow_untrusted: bool = False,
) -> GuideRun:
    """The whole chain. Never moves unless ``execute``, every check passed and ``hooks.confirm`` (if any)
    said yes.

    The parts: track the chosen frame, resolve the camera pose (:func:`resolve_camera_pose`), plan and
    check (:func:`plan_and_check`), confirm, execute (:func:`execute_trajectory`), record
    (:func:`write_run_record`, also when a part raised) with its preview next to it.

    ``task``, ``robot_backend`` and ``host`` override the config; the record holds the effective config.
    A calibration its solve marked untrusted is refused (a :class:`CalibrationError`) unless
    ``allow_untrusted``; the record says what was overridden.
    ``T_base_flange_capture`` (4, 4), eye-in-hand: the flange pose when the frame was taken; required for a
    recording (a live camera's frame is taken now, so the flange pose read from the robot is used).

    ``robot_factory(robot_config, backend, host) -> Robot`` defaults to :func:`robot.factory.make_robot`;
    tests pass one that hands out a prepared simulated robot (e.g. with a fault injected).
    Returns the run (also written as a run record); raises :class:`DeftrackError` for bad input.

    Timings in the record: ``cell_model_ms`` (the cell's collision model, built before the frame: see
    :func:`prepare_cell`), ``backend_ms`` (the robot backend built before the frame: the object and its
    kinematics, and for the simulator, whose connect holds no arm, the connect too), ``track_ms`` (the
    chosen frame), ``connect_ms`` (after the frame: a controller's link and its arm lock; next to nothing
    for the simulator, connected already), ``plan_ms``, ``checks_ms``, ``motion_ms`` and
    ``frame_to_first_command_ms``: from the frame in memory (its tracking included, reading the recording
    not) to the first motion command (:func:`plan_for_frame` and the connect after the frame), the
    operator's confirmation (``confirm_wait_ms``) and the preview drawn for it (``preview_ms``) left out.
    """

    hooks = hooks or GuideHooks()
    config = effective_config(config, task, robot_backend, host)
    if config.tracker.mode != "surface":
        # Cut depth and tool direction are measured from the object's surface, which only surface mode fits.
        raise DeftrackError(f"tracker.mode: deftrack-guide needs 'surface', got {config.tracker.mode!r} "
                            "(the paper's method fits no surface to place the tool on; use it with deftrack-track)")
    task = config.trajectory.task
    run = GuideRun(source=source_spec, task=task, backend=config.robot.backend, robot_model=config.robot.model,
                   host=config.robot.host if config.robot.backend == "ur" else None)
    hooks.run = run
    calib = load_calibration(calibration_path)
    run.untrusted_overridden = require_trusted(calib, allow_untrusted)
    run.calibration_quality = quality_summary(calib)
    if calib.setup == "eye_in_hand" and T_base_flange_capture is None and not is_live_spec(source_spec):
        # The camera rides on the flange: a recording's frame was taken wherever the arm was then, which
        # the flange pose now says nothing about (the plan would land centimetres off).
        raise DeftrackError(f"{calibration_path}: an eye_in_hand calibration on a recording needs "
                            "--capture-flange-pose (the flange pose when the frame was taken)")
    factory = robot_factory or make_robot
    record_dir = runs_folder(config, runs_dir)
    run.record_path = str(new_record_path(record_dir))
    T_flange_tcp = config.robot.T_flange_tcp
    preview_doc: dict | None = None

    try:
        if config.robot.backend == "ur":
            run.host = controller_address(config.robot.host)  # a malformed host is one line, before any I/O
        t_cell = time.perf_counter()
        prepare_cell(config, calib, T_flange_tcp)
        run.timings_ms["cell_model_ms"] = (time.perf_counter() - t_cell) * 1e3
        # What does not need the frame is built before it: the backend object and its kinematics, and for a
        # backend whose connect holds no arm (the simulator) the whole connect. A controller's link and its
        # arm lock are taken after the frame, as before: the arm is owned only once there is a frame to plan.
        t_backend = time.perf_counter()
        robot = factory(config.robot, robot_backend, host)
        with contextlib.ExitStack() as connected:
            if not robot.connect_holds_arm:
                connected.enter_context(robot)
                run.controller = controller_reported(robot)
            run.timings_ms["backend_ms"] = (time.perf_counter() - t_backend) * 1e3
            f, result, run.source = select_frame(source_spec, config, frame, reader)
            t_frame = time.perf_counter()
            run.frame, run.stamp_s, run.result, run.frame_data = f.index, f.stamp_s, result, f
            run.timings_ms["track_ms"] = result.timings_ms.get("total", float("nan"))
            if robot.connect_holds_arm:
                connected.enter_context(robot)
                run.controller = controller_reported(robot)
            run.timings_ms["connect_ms"] = (time.perf_counter() - t_frame) * 1e3
            passed = plan_for_frame(run, config, calib, robot, T_flange_tcp, T_base_flange_capture, hooks.replay)
            if not passed:  # nothing found, or a check failed
                return run
            if not execute:
                run.outcome, run.ok = Outcome.DRY_RUN, True
                run.message = "dry run: all checks passed; nothing moved (add --execute to move)"
                return run
            if hooks.preview_before_motion:  # the operator looks at it before saying yes
                t_preview = time.perf_counter()
                preview_doc = write_preview(run, config)
                run.timings_ms["preview_ms"] = (time.perf_counter() - t_preview) * 1e3
            run.confirmed_by = hooks.confirmed_by
            if hooks.confirm is not None:
                t_ask = time.perf_counter()
                go = hooks.confirm(run)
                run.timings_ms["confirm_wait_ms"] = (time.perf_counter() - t_ask) * 1e3
                if not go:
                    run.outcome, run.message = Outcome.DECLINED, "not confirmed at the prompt: nothing moved"
                    return run
            run.timings_ms["frame_to_first_command_ms"] = (
                run.timings_ms["track_ms"] + (time.perf_counter() - t_frame) * 1e3
                - run.timings_ms.get("confirm_wait_ms", 0.0) - run.timings_ms.get("preview_ms", 0.0))
            execute_trajectory(run, robot, T_flange_tcp, hooks)
            return run
    except DeftrackError as exc:
        run.outcome, run.message = Outcome.ERROR, str(exc)
        raise
    except KeyboardInterrupt:
        if run.outcome != Outcome.INTERRUPTED:
            run.outcome, run.message = Outcome.INTERRUPTED, "interrupted (Ctrl-C) before any motion"
        raise
    finally:
        try:
            preview_doc = write_preview(run, config) or preview_doc
        except Exception as exc:  # noqa: BLE001 - the record matters more than its picture
            log.warning("the preview could not be drawn: %s", exc)
        write_run_record(Path(run.record_path), run, config, calib, calibration_path, preview_doc)


def write_run_record(path: Path, run: GuideRun, config: Config, calib, calibration_path,
                     preview: dict | None = None) -> Path:
    """Write the run record atomically at ``path``: the run, the effective ``config``, the calibration used
    and (``preview``) what ``deftrack-guide show`` needs to draw the preview again."""
    now = _dt.datetime.now(_dt.UTC)
    record = {
        "tool": "deftrack-guide",
        "version": __version__,
        "time_utc": now.isoformat(),
        **run.to_dict(),
        "confirmed_by": run.confirmed_by,
        "waypoint_reached": run.waypoint_reached,
        "config": config.to_dict(),
        "calibration": {
            "path": str(calibration_path),
            "sha256": getattr(calib, "sha256", ""),
            "setup": getattr(calib, "setup", ""),
            "trusted": getattr(calib, "trusted", None),
            "quality": run.calibration_quality,
            "untrusted_reasons_overridden": run.untrusted_overridden,
        },
        "T_base_camera": None if run.T_base_camera is None else np.round(run.T_base_camera, 9).tolist(),
        "tracker_result": None if run.result is None else run.result.to_dict(),
        "timings_ms": {k: round(v, 3) for k, v in run.timings_ms.items()},
        "preview": preview,
    }
    try:
        write_json_atomic(path, record)
    except OSError as exc:
        raise DeftrackError(f"{path.parent}: cannot write the run record ({exc.strerror})") from None
    return path


def tool_direction_words(T_base_tcp: np.ndarray) -> str:
    """The tool's direction as an operator says it: ``pointing down, tilted 3 deg`` (or up/sideways)."""
    tilt = tool_tilt_deg(T_base_tcp)
    if tilt < 0.5:
        return "pointing straight down"
    if tilt <= 80:
        return f"pointing down, tilted {tilt:.0f} deg"
    return f"pointing {'sideways' if tilt <= 100 else 'up'}, {tilt:.0f} deg from straight down"
