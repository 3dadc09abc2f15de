"""``sim`` backend: a kinematic UR arm that executes path segments like ``moveL`` at ``sim_rate_hz``.

Each segment runs a trapezoidal speed profile (its ``speed_mps`` and ``accel_mps2``) along the polyline from
the current TCP pose through its waypoints. Blending is approximated: a segment with ``blend_m > 0`` keeps
its speed through the corners and passes exactly through every waypoint (a real controller cuts each
corner by up to the blend radius); with ``blend_m == 0`` it stops at every waypoint. Orientation turns
about a constant axis between waypoints; a piece of the path is as long as
:func:`robot.motion.move_length_m` says (the one rule the emulator follows too), so a pure re-orientation
also takes time. Joints follow by IK, each sample's solution nearest the previous one, all samples of a
motion solved at once (:meth:`URKinematics.ik_path`). A :class:`~robot.moves.JointMove` (moveJ) moves every
joint straight in joint space, the leading one on a trapezoid at its speed and acceleration. A segment
whose joint speeds would exceed the model's limits is slowed down as a whole until they fit. The executed
TCP and joint trajectory is recorded in :attr:`SimRobot.trajectory`.

Time runs as fast as it computes unless ``SimRobot(config, real_time=True)``. Faults
can be injected for tests and rehearsals (:meth:`SimRobot.inject_protective_stop`,
:meth:`SimRobot.inject_connection_loss`).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from deftrack.core.errors import ConfigError
from deftrack.core.transforms import check_transform
from robot.base import ConnectionLost, MoveResult, PathSegment, ProtectiveStop, Robot, RobotError, RobotState
from robot.config import RobotConfig
from robot.kinematics import URKinematics
from robot.motion import PosePolyline, trapezoid_times
from robot.moves import JointMove

#: One IK step larger than this (rad) is a branch switch at a singularity, not motion.
_MAX_IK_STEP_RAD = 0.5
#: Margin below the joint speed limits when a segment is slowed down.
_SPEED_MARGIN = 0.98
_MAX_SLOWDOWNS = 8


@dataclass
class SimTrajectory:
    """What the simulated arm did: samples at ``sim_rate_hz`` (the last of each move may be closer).

    t_s        : (K,) simulated time, seconds since connect().
    q          : (K, 6) joint positions, rad.
    T_base_tcp : (K, 4, 4) TCP poses, base frame, metres.
    """

    t_s: np.ndarray
    q: np.ndarray
    T_base_tcp: np.ndarray

    @property
    def xyz_m(self) -> np.ndarray:
        """(K, 3) TCP positions, base frame."""
        return self.T_base_tcp[:, :3, 3]


class _PlanError(Exception):
    pass


class _JointLine:
    """Joint targets ``nodes`` (n + 1, 6) rad joined straight in joint space (moveJ), parameterised by the
    leading joint's travel ``s`` (rad) from ``nodes[0]``."""

    def __init__(self, nodes: np.ndarray) -> None:
        self.nodes = np.asarray(nodes, dtype=float).reshape(-1, 6)
        self.s_nodes = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(self.nodes, axis=0)).max(axis=1))])
        self.length = float(self.s_nodes[-1])

    def joints(self, s: np.ndarray | float) -> np.ndarray:
        """(K, 6) (or (6,)) joints at travel ``s`` (rad), clamped to the path."""
        s_arr = np.atleast_1d(np.asarray(s, dtype=float))
        out = np.column_stack([np.interp(s_arr, self.s_nodes, self.nodes[:, j]) for j in range(6)])
        return out if np.ndim(s) else out[0]


@dataclass
class _Motion:
    """One trapezoid along a polyline, pre-computed: times (K,), arc positions (K,), joints (K, 6)."""

    line: PosePolyline | _JointLine
    accel_mps2: float
    t_s: np.ndarray
    s_m: np.ndarray
    q: np.ndarray
    speed_scale: float


class SimRobot(Robot):
    """Kinematic simulation of the configured UR model, starting at ``config.sim_start_joints``."""

    #: Connecting sets a flag: nothing outside the process is held (the kinematics are built in __init__).
    connect_holds_arm = False

    def __init__(self, config: RobotConfig, real_time: bool = False) -> None:
        self.config = config
        self.real_time = real_time
        self.kin = URKinematics(config.model, config.T_flange_tcp)
        self.dt_s = 1.0 / config.sim_rate_hz
        self._q = np.array(config.sim_start_joints, dtype=float)
        if not self.kin.within_limits(self._q):
            q_min, q_max = float(self.kin.q_min.min()), float(self.kin.q_max.max())
            raise ConfigError(f"robot.sim_start_joints: {list(config.sim_start_joints)} are outside the "
                              f"{config.model} joint limits [{q_min:.4f}, {q_max:.4f}] rad")
        # The TCP pose is cached so other threads never touch the kinematics' shared Pinocchio data.
        self._T_now = self.kin.fk_tcp(self._q)
        self._t_s = 0.0
        self._connected = False
        self._lost = False
        self._safety_mode = "normal"
        self._moving = False
        self._stop_request = threading.Event()
        self._lock = threading.Lock()
        self._faults: list[tuple[str, float]] = []
        # One list of (t_s, q, T) samples: a single append per tick, so a Ctrl-C arriving between two
        # statements cannot leave the time, joint and pose records of different lengths.
        self._rec: list[tuple[float, np.ndarray, np.ndarray]] = []

    # ------------------------------------------------------------------------- connection and state
    def connect(self) -> None:
        self._connected = True
        self._lost = False

    def disconnect(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected and not self._lost

    def _require(self) -> None:
        if self._lost:
            raise ConnectionLost("connection to the simulated controller was lost; connect() again")
        if not self._connected:
            raise RobotError("simulated robot is not connected; call connect() first")

    def info(self) -> dict:
        return {"backend": "sim", "model": self.config.model, "host": None, "version": None, "serial": None}

    def state(self) -> RobotState:
        if not self.is_connected:
            return RobotState(connected=False, robot_mode="disconnected", safety_mode=self._safety_mode)
        return RobotState(connected=True, robot_mode="running", safety_mode=self._safety_mode,
                          program_running=self._moving, moving=self._moving)

    def set_tcp(self, T_flange_tcp: np.ndarray) -> None:
        self._require()
        if self._moving:
            raise RobotError("cannot change the TCP while the simulated robot is moving")
        self.kin.set_tcp(check_transform(T_flange_tcp, "T_flange_tcp"))
        with self._lock:
            self._T_now = self.kin.fk_tcp(self._q)

    def get_tcp_pose(self) -> np.ndarray:
        self._require()
        with self._lock:
            return self._T_now.copy()

    def get_joints(self) -> np.ndarray:
        self._require()
        with self._lock:
            return self._q.copy()

    def stop(self) -> None:
        """Ask a running :meth:`move_path` (in any thread) to decelerate and stop; no-op when idle."""
        if self._moving:
            self._stop_request.set()

    # ------------------------------------------------------------------------- faults
    def inject_protective_stop(self, at_s: float) -> None:
        """Trip a protective stop ``at_s`` seconds into the next :meth:`move_path`."""
        self._faults.append(("protective_stop", float(at_s)))

    def inject_connection_loss(self, at_s: float) -> None:
        """Drop the connection ``at_s`` seconds into the next :meth:`move_path`."""
        self._faults.append(("connection_loss", float(at_s)))

    def unlock_protective_stop(self) -> None:
        """Clear a protective stop (the operator's 'unlock' on the pendant)."""
        self._require()
        self._safety_mode = "normal"

    # ------------------------------------------------------------------------- recording
    @property
    def trajectory(self) -> SimTrajectory:
        """Everything executed since connect() / :meth:`clear_trajectory`."""
        rec = list(self._rec)
        if not rec:
            return SimTrajectory(np.zeros(0), np.zeros((0, 6)), np.zeros((0, 4, 4)))
        return SimTrajectory(np.array([r[0] for r in rec]), np.array([r[1] for r in rec]),
                             np.array([r[2] for r in rec]))

    def clear_trajectory(self) -> None:
        self._rec = []

    def _record(self, q: np.ndarray, T: np.ndarray | None = None, owned: bool = False) -> None:
        """Record joints ``q`` (and their TCP ``T``) now; ``owned``: ``q`` is a row of a planned motion,
        never written again, so it is kept as it is rather than copied."""
        T = self.kin.fk_tcp(q) if T is None else T
        with self._lock:
            self._q = q
            self._T_now = T
        self._rec.append((self._t_s, q if owned else q.copy(), T))

    # ------------------------------------------------------------------------- planning
    def _ik_step(self, T: np.ndarray, q_prev: np.ndarray) -> np.ndarray:
        q = self.kin.ik_near(T, q_prev, max_step_rad=_MAX_IK_STEP_RAD)
        if q is None:
            q = self.kin.ik(T, q_prev)
            if q is None:
                p = T[:3, 3]
                raise _PlanError(f"pose at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is out of reach")
            step = float(np.max(np.abs(q - q_prev)))
            if step > _MAX_IK_STEP_RAD:
                raise _PlanError(f"joints would jump {step:.2f} rad at ({T[0, 3]:.3f}, {T[1, 3]:.3f}, "
                                 f"{T[2, 3]:.3f}) m: the move passes through a singularity")
        return q

    def _ik_along(self, line: PosePolyline, s: np.ndarray, q0: np.ndarray) -> np.ndarray:
        """(K, 6) joints at the lengths ``s`` (K,) of ``line`` from ``q0``, every sample's IK at once."""
        poses = line.poses(s)
        q, solved = self.kin.ik_path_arrays(poses, q0)
        if not solved.all():
            p = poses[int(np.argmin(solved))][:3, 3]
            raise _PlanError(f"pose at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is out of reach")
        steps = np.abs(np.diff(np.vstack([q0, q]), axis=0)).max(axis=1) if len(q) else np.zeros(0)
        if len(steps) and steps.max() > _MAX_IK_STEP_RAD:
            k = int(np.argmax(steps > _MAX_IK_STEP_RAD))
            T = poses[k]
            raise _PlanError(f"joints would jump {steps[k]:.2f} rad at ({T[0, 3]:.3f}, {T[1, 3]:.3f}, "
                             f"{T[2, 3]:.3f}) m: the move passes through a singularity")
        return q

    def _plan_joint_motion(self, move: JointMove, q0: np.ndarray) -> _Motion:
        """A joint move from ``q0`` through ``move.joints_rad``: the leading joint on a trapezoid at the
        move's speed and acceleration, slowed down until every joint speed is within its limit."""
        if move.speed_radps <= 0 or move.accel_radps2 <= 0:
            raise _PlanError(f"speed_radps and accel_radps2 must be > 0, got {move.speed_radps}, "
                             f"{move.accel_radps2}")
        targets = [np.asarray(q, dtype=float).reshape(6) for q in move.joints_rad]
        for q in targets:
            if not np.all(np.isfinite(q)) or not self.kin.within_limits(q):
                raise _PlanError(f"joint target {np.round(q, 4).tolist()} rad is not finite or outside the limits")
        line = _JointLine(np.vstack([q0] + targets))
        scale = 1.0
        for _ in range(_MAX_SLOWDOWNS):
            t, s = trapezoid_times(line.length, move.speed_radps * scale, move.accel_radps2 * scale * scale,
                                   self.dt_s)
            q = line.joints(s) if len(s) else np.zeros((0, 6))
            dts = np.diff(np.concatenate([[0.0], t]))
            qd = np.abs(np.diff(np.vstack([q0, q]), axis=0)) / dts[:, None]
            ratio = float((qd / self.kin.qd_max).max()) if len(t) else 0.0
            if ratio <= 1.0:
                return _Motion(line, move.accel_radps2 * scale * scale, t, s, q, scale)
            scale *= _SPEED_MARGIN / ratio
        raise _PlanError(f"joint speed limits cannot be met even at {scale:.3f} x the commanded speed")

    def _plan_motion(self, line: PosePolyline, speed: float, accel: float, q0: np.ndarray) -> _Motion:
        """Joints along one trapezoid; slowed down until every joint speed is within its limit."""
        scale = 1.0
        for _ in range(_MAX_SLOWDOWNS):
            t, s = trapezoid_times(line.length, speed * scale, accel * scale * scale, self.dt_s)
            q = self._ik_along(line, s, q0)
            dts = np.diff(np.concatenate([[0.0], t]))
            qd = np.abs(np.diff(np.vstack([q0, q]), axis=0)) / dts[:, None]
            ratio = float((qd / self.kin.qd_max).max()) if len(t) else 0.0
            if ratio <= 1.0:
                return _Motion(line, accel * scale * scale, t, s, q, scale)
            scale *= _SPEED_MARGIN / ratio
        raise _PlanError(f"joint speed limits cannot be met even at {scale:.3f} x the commanded speed")

    def _motions(self, seg: PathSegment, T_start: np.ndarray, q_start: np.ndarray) -> list[_Motion]:
        if seg.speed_mps <= 0 or seg.accel_mps2 <= 0:
            raise _PlanError(f"speed_mps and accel_mps2 must be > 0, got {seg.speed_mps}, {seg.accel_mps2}")
        nodes = [T_start] + [check_transform(T, f"segment {seg.name!r} waypoint") for T in seg.waypoints]
        groups = [nodes] if seg.blend_m > 0 else [[a, b] for a, b in zip(nodes[:-1], nodes[1:], strict=True)]
        motions, q = [], q_start
        for g in groups:
            m = self._plan_motion(PosePolyline(g), seg.speed_mps, seg.accel_mps2, q)
            motions.append(m)
            if len(m.q):
                q = m.q[-1]
        return motions

    # ------------------------------------------------------------------------- execution
    def _decelerate(self, m: _Motion, k: int, q: np.ndarray) -> None:
        """From sample k of motion m, brake at the motion's acceleration along the same path."""
        s0 = m.s_m[k]
        v = (m.s_m[k] - (m.s_m[k - 1] if k > 0 else 0.0)) / self.dt_s
        t = 0.0
        while v > 1e-9:
            t += self.dt_s
            v_new = max(0.0, v - m.accel_mps2 * self.dt_s)
            s0 = min(m.line.length, s0 + 0.5 * (v + v_new) * self.dt_s)
            v = v_new
            try:
                q = m.line.joints(s0) if isinstance(m.line, _JointLine) else self._ik_step(m.line.pose(s0), q)
            except _PlanError:
                break
            self._advance(q)

    def _advance(self, q: np.ndarray, T: np.ndarray | None = None, owned: bool = False) -> None:
        self._t_s += self.dt_s
        self._record(q, T, owned)
        if self.real_time:
            lag = self._wall_start + (self._t_s - self._t_start) - time.monotonic()
            if lag > 0:
                time.sleep(lag)

    def _fault_due(self) -> str | None:
        elapsed = self._t_s - self._t_start
        for i, (kind, at_s) in enumerate(self._faults):
            if elapsed >= at_s:
                del self._faults[i]
                return kind
        return None

    def _run_motion(self, m: _Motion) -> tuple[str | None, int]:
        """Execute one planned motion; returns (why it stopped or None, waypoints reached)."""
        if len(m.t_s) == 0:
            # Already there: every waypoint of this motion is reached without moving.
            return None, len(m.line.s_nodes) - 1
        reached = 0
        k = 0
        # The TCP of every sample of the motion at once (the same DH product as fk_tcp); the step loop below
        # is plain Python on lists, a few microseconds a step.
        T_all = self.kin.fk_batch(m.q)
        s_m, s_nodes = m.s_m.tolist(), m.line.s_nodes.tolist()
        stop_requested = self._stop_request.is_set
        try:
            for k in range(len(s_m)):
                fault = self._fault_due() if self._faults else None
                stopping = stop_requested()
                if fault or stopping:
                    when = f"t={self._t_s - self._t_start:.2f} s"
                    if fault == "protective_stop":
                        # A protective stop brakes within a few milliseconds: the arm holds where it is.
                        self._safety_mode = "protective_stop"
                        return f"protective stop at {when}", reached
                    if fault == "connection_loss":
                        self._lost = True
                        return f"connection lost at {when}", reached
                    if stopping:
                        if k > 0:
                            self._decelerate(m, k - 1, self._q.copy())
                        return f"stopped by stop() at {when}", reached
                self._advance(m.q[k], T_all[k], owned=True)
                while reached + 1 < len(s_nodes) and s_m[k] >= s_nodes[reached + 1] - 1e-12:
                    reached += 1
        except KeyboardInterrupt:
            if k > 0:
                self._decelerate(m, k - 1, self._q.copy())
            raise
        return None, reached

    def move_path(self, segments: list[PathSegment | JointMove]) -> MoveResult:
        """Run the segments in order. Returns, never raises, for a fault or stop during the motion;
        raises :class:`ProtectiveStop` when asked to move while a protective stop is active and
        :class:`ConnectionLost` after the connection dropped. On Ctrl-C the arm is braked, then the
        KeyboardInterrupt propagates. ``waypoints_done`` counts the waypoints reached, over all segments."""
        self._require()
        if self._safety_mode != "normal":
            raise ProtectiveStop(f"simulated robot is in {self._safety_mode}; unlock it before moving")
        self._stop_request.clear()
        self._t_start = self._t_s
        self._wall_start = time.monotonic()
        if not self._rec:
            self._record(self._q.copy())
        self._moving = True
        done = 0
        scales: list[float] = []
        try:
            for seg in segments:
                if not (seg.joints_rad if isinstance(seg, JointMove) else seg.waypoints):
                    continue
                q0 = self._q.copy()
                try:
                    motions = ([self._plan_joint_motion(seg, q0)] if isinstance(seg, JointMove)
                               else self._motions(seg, self.kin.fk_tcp(q0), q0))
                except _PlanError as exc:
                    return self._result(False, True, f"segment {seg.name!r}: {exc}", done, scales)
                for m in motions:
                    scales.append(m.speed_scale)
                    why, reached = self._run_motion(m)
                    done += reached
                    if why is not None:
                        return self._result(False, True, why, done, scales)
            final = self.kin.fk_tcp(self._q)
            last = segments[-1] if segments else None
            if isinstance(last, JointMove) and last.joints_rad:
                target = self.kin.fk_tcp(np.asarray(last.joints_rad[-1], dtype=float))
            else:
                target = last.waypoints[-1] if last is not None and last.waypoints else final
            err = float(np.linalg.norm(final[:3, 3] - target[:3, 3]))
            if err > self.config.final_pose_tolerance_m:
                return self._result(False, False, f"final pose {err * 1000:.2f} mm from the last waypoint",
                                    done, scales)
            return self._result(True, False, "", done, scales)
        finally:
            self._moving = False
            self._stop_request.clear()

    def _result(self, ok: bool, stopped: bool, reason: str, done: int, scales: list[float]) -> MoveResult:
        return MoveResult(
            ok=ok, stopped=stopped, reason=reason, final_T_base_tcp=self._T_now.copy(), waypoints_done=done,
            duration_s=self._t_s - self._t_start, extra={"speed_scale": scales},
        )
