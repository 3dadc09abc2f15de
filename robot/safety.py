"""Checks a trajectory must pass before the robot moves. Nothing here moves anything.

Every check always runs, so the report lists every problem at once; each failure names the waypoint
(index into ``Trajectory.poses`` and its name) and the reason.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from robot import ik_kernels
from robot.cell_geometry import cell_parts
from robot.collision import CellCollision, Clearance, check_moves
from robot.config import SafetyConfig, TrajectoryConfig
from robot.kinematics import ConfigSignature, URKinematics
from robot.moves import joint_move_target
from robot.reach import walk_path_arrays
from robot.trajectory import Trajectory

#: How many individual failures a check's detail spells out before summarising the rest.
_MAX_LISTED = 4


@dataclass
class Check:
    name: str
    ok: bool
    detail: str


@dataclass
class SafetyReport:
    """checks : one per rule, in a fixed order.
    joints   : per waypoint of the trajectory, the (6,) IK solution (rad) reached continuously from the
               current joints, or None where there is none.
    clearances: per move, its closest approach to the cell, the object or the arm itself.
    q_start  : (6,) the joints the trajectory was checked from (rad).
    timings_ms: how long the reach walk (IK of every sample) and the collision check took."""

    checks: list[Check]
    joints: list[np.ndarray | None] = field(default_factory=list)
    clearances: list[Clearance] = field(default_factory=list)
    q_start: np.ndarray | None = None
    timings_ms: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def failures(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def to_text(self) -> str:
        """One line per check: ``PASS name: detail`` / ``FAIL name: detail``."""
        return "\n".join(f"{'PASS' if c.ok else 'FAIL'} {c.name}: {c.detail}" for c in self.checks)

    def to_dict(self) -> dict:
        return {
            "ok": self.ok,
            "checks": [{"name": c.name, "ok": c.ok, "detail": c.detail} for c in self.checks],
            "joints_rad": [None if q is None else [float(v) for v in q] for q in self.joints],
            "clearances": [clearance_json(c) for c in self.clearances],
        }


def clearance_json(c: Clearance) -> dict:
    """One move's closest approach for the JSON ``checks``: move, clearance_m, fraction, link, other; and the
    same (without the move) for the closest approach to the cell (``to_cell``: table, camera, object,
    obstacles) and between the arm's own parts (``to_self``), None where no such pair was checked."""
    def one(x: Clearance) -> dict:
        return {"clearance_m": round(float(x.clearance_m), 5), "fraction": round(float(x.fraction), 3),
                "link": x.link, "other": x.other}

    return {"move": c.move, **one(c), "to_cell": one(c.to_cell) if c.to_cell else None,
            "to_self": one(c.to_self) if c.to_self else None}


def clearance_words(c: Clearance) -> str:
    """``43 mm to the cell, 33 mm between the arm's own parts`` (what was checked of the two)."""
    words = []
    if c.to_cell is not None:
        words.append(f"{c.to_cell.clearance_m * 1000:.0f} mm to the cell")
    if c.to_self is not None:
        words.append(f"{c.to_self.clearance_m * 1000:.0f} mm between the arm's own parts")
    return ", ".join(words) or "nothing to check"


def _check(name: str, problems: list[str], ok_detail: str) -> Check:
    if not problems:
        return Check(name, True, ok_detail)
    listed = "; ".join(problems[:_MAX_LISTED])
    more = f"; and {len(problems) - _MAX_LISTED} more" if len(problems) > _MAX_LISTED else ""
    return Check(name, False, listed + more)


def _wp(i: int, names: list[str]) -> str:
    return "current pose" if i < 0 else f"waypoint {i} ({names[i]})"


def _where(i_from: int, i_to: int, d_m: float, seg_len_m: float, names: list[str]) -> str:
    if d_m >= seg_len_m - 1e-12:
        return _wp(i_to, names)
    start = _wp(i_from, names)
    return f"between {start} and {_wp(i_to, names)}, {d_m * 1000:.1f} mm along the move from {start}"


def check_trajectory(traj: Trajectory, kin: URKinematics, safety: SafetyConfig, traj_cfg: TrajectoryConfig,
                     q_current: np.ndarray, T_base_camera: np.ndarray | None = None,
                     T_flange_camera: np.ndarray | None = None,
                     object_box_m: tuple[np.ndarray, np.ndarray] | None = None) -> SafetyReport:
    """Check ``traj`` for the robot at joints ``q_current`` (6,) rad with ``kin``'s TCP.

    The cell for the collision check: the table and ``safety.obstacles`` always; the eye-to-hand camera
    (and its stand) at ``T_base_camera`` (4, 4), or the eye-in-hand camera at ``T_flange_camera`` (4, 4);
    the object's box ``object_box_m`` ((3,) min, (3,) max, base frame) when known.

    Rules: workspace box and table floor (base frame; the moves are straight lines, so checking the
    waypoints covers the convex box and half-space), speed and acceleration caps, path length, IK reach
    and joint limits at every waypoint and every ``segment_check_step_m`` along the moves between them
    (starting from the current pose), no configuration change and no joint step above
    ``max_joint_step_rad`` between consecutive samples, the first target within
    ``max_start_distance_m`` of the current TCP, and no part of the arm or tool within
    ``min_clearance_m`` of the cell, the object or its other links along every move.
    """
    cell = {"T_base_camera": T_base_camera, "T_flange_camera": T_flange_camera, "object_box_m": object_box_m}
    q_current = np.asarray(q_current, dtype=float).reshape(6)
    names = traj.names
    mats = traj.matrices
    P = traj.positions_m
    lo, hi = np.asarray(safety.workspace_min_m), np.asarray(safety.workspace_max_m)
    checks: list[Check] = []

    # Every comparison below is written so that NaN fails it: NaN is neither inside a limit nor outside it.
    problems = []
    M = traj.matrix_array()
    finite = np.isfinite(M).all(axis=(1, 2))
    # Only the waypoints with something to say are looked at one by one (in order, as every one would be).
    outside = ~finite | (P < lo).any(axis=1) | (P > hi).any(axis=1) if len(P) else finite
    for i in np.flatnonzero(outside).tolist():
        p = P[i]
        if not finite[i]:
            problems.append(f"{_wp(i, names)}: pose is not finite (NaN or infinity)")
            continue
        for k, axis in enumerate("xyz"):
            if p[k] < lo[k]:
                problems.append(f"{_wp(i, names)}: {axis}={p[k]:.3f} m below the workspace minimum {lo[k]:.3f} m")
            elif p[k] > hi[k]:
                problems.append(f"{_wp(i, names)}: {axis}={p[k]:.3f} m above the workspace maximum {hi[k]:.3f} m")
    checks.append(_check("workspace", problems,
                         f"all {len(P)} waypoints inside the box {lo.tolist()}..{hi.tolist()} m"))

    problems = [f"{_wp(i, names)}: z={P[i, 2]:.3f} m below the table floor {safety.table_z_m:.3f} m"
                for i in np.flatnonzero(~(P[:, 2] >= safety.table_z_m)).tolist()]
    checks.append(_check("table", problems, f"lowest waypoint z={P[:, 2].min():.3f} m >= {safety.table_z_m:.3f} m"))

    problems = [f"{name} {getattr(traj_cfg, name):.3f} m/s > max_speed_mps {safety.max_speed_mps:.3f} m/s"
                for name in ("cut_speed_mps", "approach_speed_mps")
                if not getattr(traj_cfg, name) <= safety.max_speed_mps]
    checks.append(_check("speed", problems, f"cut {traj_cfg.cut_speed_mps:.3f} m/s, approach "
                         f"{traj_cfg.approach_speed_mps:.3f} m/s <= {safety.max_speed_mps:.3f} m/s"))

    problems = ([f"accel_mps2 {traj_cfg.accel_mps2:.3f} m/s^2 > max_accel_mps2 {safety.max_accel_mps2:.3f} m/s^2"]
                if not traj_cfg.accel_mps2 <= safety.max_accel_mps2 else [])
    checks.append(_check("acceleration", problems,
                         f"{traj_cfg.accel_mps2:.3f} m/s^2 <= {safety.max_accel_mps2:.3f} m/s^2"))

    length = traj.path_length_m
    problems = ([f"path length {length:.3f} m > max_path_length_m {safety.max_path_length_m:.3f} m"]
                if not length <= safety.max_path_length_m else [])
    checks.append(_check("path_length", problems, f"{length:.3f} m <= {safety.max_path_length_m:.3f} m"))

    joint_into = set()
    if traj_cfg.approach_move == "joint":
        joint_into.add(0)
    if traj_cfg.retreat_move == "joint" and len(mats) > 1:
        joint_into.add(len(mats) - 1)
    t0 = time.perf_counter()
    T_now = kin.fk_tcp(q_current)
    joint_checks, joints, per_wp = _joint_space_checks(M, names, kin, safety, q_current, T_now, joint_into,
                                                       finite.tolist())
    t_walk = time.perf_counter()
    checks.extend(joint_checks)

    dist = float(np.linalg.norm(mats[0][:3, 3] - T_now[:3, 3]))
    problems = ([f"{_wp(0, names)} is {dist:.3f} m from the current TCP, more than max_start_distance_m "
                 f"{safety.max_start_distance_m:.3f} m"] if not dist <= safety.max_start_distance_m else [])
    checks.append(_check("start_distance", problems, f"{dist:.3f} m <= {safety.max_start_distance_m:.3f} m"))

    home = joints[-1] if traj_cfg.return_home and joints and joints[-1] is not None else None
    t_col = time.perf_counter()
    collision, clearances = _collision_check(traj, kin, safety, q_current, T_now[:3, 3], per_wp, cell, home,
                                             frozenset(joint_into))
    checks.append(collision)
    timings_ms = {"reach_walk": (t_walk - t0) * 1e3, "collision": (time.perf_counter() - t_col) * 1e3}

    return SafetyReport(checks, joints, clearances, q_current.copy(), timings_ms)


#: The moves of a trajectory as the checks and the report name them: (label, first waypoint, last waypoint).
def trajectory_moves(names: list[str]) -> list[tuple[str, int, int]]:
    """``[(label, first, last)]`` waypoint index ranges of the moves: current -> approach, approach ->
    start (the plunge), start -> end (the cut), end -> retreat; a move ends at its ``last`` waypoint and
    starts from the one before its ``first`` (-1: the current pose)."""
    k = len(names)
    moves = [("current", "approach", 0, 0), ("approach", "start", 1, 1), ("start", "end", 2, k - 2),
             ("end", "retreat", k - 1, k - 1)]
    return [(f"move {i} ({a} -> {b})", lo, hi) for i, (a, b, lo, hi) in enumerate(moves) if lo <= hi]


def _joint_space_checks(mats: np.ndarray, names: list[str], kin: URKinematics, safety: SafetyConfig,
                        q_current: np.ndarray, T_now: np.ndarray, joint_into: set[int], finite: list[bool]
                        ) -> tuple[list[Check], list[np.ndarray | None], list[np.ndarray]]:
    """Reach, joint limits, configuration and joint steps along current -> waypoint 0 -> ... -> last
    (``mats`` (K, 4, 4) the waypoints' poses),
    the joints at each waypoint (None where IK failed there) and, per waypoint, the joints of every
    sample of the move into it ((n, 6); rows of NaN where IK failed).

    T_now: (4, 4) the TCP at ``q_current``. finite: per waypoint, whether its pose is finite (the others
    are out of reach and skipped).
    joint_into: the waypoints reached by a joint move: solved once, nearest the joints before, and not
    walked (a joint move goes straight in joint space; its path is checked for collisions)."""
    reach, limits, flips, steps = [], [], [], []
    # The linear moves in runs between joint moves, each run walked at once (the line into waypoint i starts
    # at waypoint i - 1 whatever the joints); a joint move's target solved alone.
    runs: list[tuple[str, np.ndarray, list[int]]] = []
    T_prev = T_now
    line_from: dict[int, np.ndarray] = {}  # the pose the line into each waypoint starts from
    for i, T in enumerate(mats):
        if not finite[i]:
            continue
        line_from[i] = T_prev
        if i in joint_into:
            runs.append(("joint", T_prev, [i]))
        elif runs and runs[-1][0] == "line":
            runs[-1][2].append(i)
        else:
            runs.append(("line", T_prev, [i]))
        T_prev = T
    # The runs walked one after the other (each from the joints the last one reached), every sample's
    # figures as arrays in motion order: its waypoint, whether it is on a line, its joints (NaN: none), its
    # step from the joints before and that step's joint, its distance along its line and its pose.
    q_prev = q_current
    wp_l, line_l, Q_l, ok_l, step_l, joint_l, d_l, T_l = [], [], [], [], [], [], [], []
    for kind, T_from, wps in runs:
        if kind == "joint":
            i = wps[0]
            q = joint_move_target(kin, mats[i], q_prev)
            wp_l.append([i])
            line_l.append([False])
            Q_l.append(np.full((1, 6), np.nan) if q is None else q[None, :])
            ok_l.append([q is not None])
            step_l.append([0.0])
            joint_l.append([0])
            d_l.append([0.0])
            T_l.append(mats[i][None])
        else:
            w = walk_path_arrays(kin, q_prev, T_from, mats[wps], safety.segment_check_step_m)
            wp_l.append(np.repeat(wps, w.counts))
            line_l.append(np.ones(len(w.Q), dtype=bool))
            Q_l += [w.Q]
            ok_l.append(w.solved)
            step_l.append(w.step_rad)
            joint_l.append(w.step_joint)
            d_l.append(w.d_m)
            T_l.append(w.poses)
        if np.any(ok_l[-1]):
            q_prev = Q_l[-1][np.flatnonzero(ok_l[-1])[-1]]
    n_samples = sum(len(x) for x in wp_l)
    no_samples = np.zeros((0, 6))  # shared by the waypoints without samples (never written)
    per_wp: list[np.ndarray] = [no_samples] * len(mats)
    at_wp: list[np.ndarray | None] = [None] * len(mats)
    max_step = 0.0
    if not n_samples:
        sig_last = kin.signature_codes(q_current[None, :])[0]
    else:
        wp, line, solved = np.concatenate(wp_l), np.concatenate(line_l), np.concatenate(ok_l)
        Q, step = np.vstack(Q_l), np.concatenate(step_l)
        # Each solved sample's configuration against the one before it (the current joints' for the first),
        # the largest step on the lines and the samples with something to report, in one compiled pass.
        limit = safety.max_joint_step_rad
        max_step, before, after, flagged_mask, sig_last = kin.path_changes(Q, solved, line, step, q_current, limit)

        def where(k: int) -> str:
            i = int(wp[k])
            if not line[k]:
                return f"{_wp(i, names)} (joint move)"
            seg_len_m = float(np.linalg.norm(mats[i][:3, 3] - line_from[i][:3, 3]))
            return _where(i - 1, i, float(d_m[k]), seg_len_m, names)

        flagged = np.flatnonzero(flagged_mask).tolist()
        if flagged:  # the figures only a failure's words need
            step_joint, d_m, poses = np.concatenate(joint_l), np.concatenate(d_l), np.concatenate(T_l)
        for k in flagged:
            if not solved[k]:
                if kin.ik_all(poses[k]):
                    limits.append(f"{where(k)}: every IK solution is outside the joint limits")
                else:
                    reach.append(f"{where(k)}: out of reach (no IK solution)")
                continue
            if step[k] > limit:
                steps.append(f"{where(k)}: joint {int(step_joint[k]) + 1} steps {float(step[k]):.3f} rad > "
                             f"max_joint_step_rad {limit:.3f} rad")
            if (before[k] != after[k]).any():
                flips.append(f"{where(k)}: configuration changes from ({ConfigSignature(*before[k].tolist())}) to "
                             f"({ConfigSignature(*after[k].tolist())})")
        bounds = np.flatnonzero(np.concatenate([wp[1:] != wp[:-1], [True]]))
        starts = np.concatenate([[0], bounds[:-1] + 1])
        wp_list, solved_list = wp.tolist(), solved.tolist()
        for s0, s1 in zip(starts.tolist(), bounds.tolist(), strict=True):
            i = wp_list[s0]
            per_wp[i] = Q[s0:s1 + 1]
            at_wp[i] = Q[s1] if solved_list[s1] else None
    for i in range(len(mats)):
        if not finite[i]:
            reach.append(f"{_wp(i, names)}: out of reach (pose is not finite)")
    return [
        _check("reach", reach, f"{len(mats)} waypoints and {n_samples} samples along the moves reachable"),
        _check("joint_limits", limits, "all IK solutions inside the joint limits"),
        _check("configuration", flips, f"one configuration throughout ({ConfigSignature(*sig_last.tolist())})"),
        _check("joint_step", steps, f"largest joint step {max_step:.3f} rad <= {safety.max_joint_step_rad:.3f} rad"),
    ], at_wp, per_wp


#: The collision model of each cell seen lately, by everything but the object's box (which moves from frame
#: to frame and is updated in place): building it is most of a check's cost.
_CELLS: OrderedDict[tuple, CellCollision] = OrderedDict()
_CELLS_KEPT = 8
_CELLS_LOCK = threading.Lock()


def cell_collision(kin: URKinematics, safety: SafetyConfig, T_base_camera: np.ndarray | None = None,
                   T_flange_camera: np.ndarray | None = None,
                   object_box_m: tuple[np.ndarray, np.ndarray] | None = None) -> CellCollision:
    """The :class:`CellCollision` of the cell (see :func:`robot.cell_geometry.cell_parts`), built once per
    cell and kept; the object's box ((3,) min, (3,) max, base frame, metres) is set on it each call.
    Not for use from two threads at once (:func:`check_trajectory` holds a lock around it)."""
    def pose_key(T):
        return None if T is None else np.asarray(T, dtype=float).round(9).tobytes()

    key = (kin.ur.name, pose_key(kin.T_flange_tcp), pose_key(T_base_camera), pose_key(T_flange_camera),
           object_box_m is not None, safety.min_clearance_m, safety.link_margin_m, safety.table_z_m,
           safety.camera_mount_xy_m, safety.camera_mount_radius_m, safety.tool_holder_radius_m,
           safety.tool_holder_length_m, safety.tool_shank_radius_m, safety.tool_tip_length_m,
           repr(safety.obstacles))
    cc = _CELLS.get(key)
    if cc is None:
        cc = CellCollision(kin.pin_model, cell_parts(kin.ur, kin.T_flange_tcp, safety, T_base_camera=T_base_camera,
                                                     T_flange_camera=T_flange_camera, object_box_m=object_box_m),
                           safety.min_clearance_m)
        _CELLS[key] = cc
        while len(_CELLS) > _CELLS_KEPT:
            _CELLS.popitem(last=False)
    else:
        _CELLS.move_to_end(key)
        if object_box_m is not None:
            cc.set_object_box(*object_box_m)
    return cc


def _collision_check(traj: Trajectory, kin: URKinematics, safety: SafetyConfig, q_current: np.ndarray,
                     p_now: np.ndarray, per_wp: list[np.ndarray], cell: dict, q_retreat_for_home: np.ndarray | None,
                     joint_into: frozenset[int] = frozenset()) -> tuple[Check, list[Clearance]]:
    """The arm, the tool and the cell along every move (:mod:`robot.collision`), from the joints of the
    reach walk (the first from ``q_current`` (6,) rad, its TCP at ``p_now`` (3,) m, base frame); a move with a
    sample out of reach is not checked (the reach check has failed)."""
    with _CELLS_LOCK:
        cc = cell_collision(kin, safety, **cell)
        return _check_cell_moves(cc, traj, kin, q_current, p_now, per_wp, q_retreat_for_home, joint_into)


def _check_cell_moves(cc: CellCollision, traj: Trajectory, kin: URKinematics, q_current: np.ndarray,
                      p_now: np.ndarray, per_wp: list[np.ndarray], q_retreat_for_home: np.ndarray | None,
                      joint_into: frozenset[int]) -> tuple[Check, list[Clearance]]:
    names = traj.names
    # The TCP's straight line into each waypoint (from the current TCP for the first), m.
    line_m = np.linalg.norm(np.diff(np.vstack([p_now, traj.positions_m]), axis=0), axis=1)
    moves, skipped, linear_rows = [], [], []
    for label, lo, hi in trajectory_moves(names):
        if lo == 0:
            q0 = q_current
        else:
            q0 = per_wp[lo - 1][-1] if len(per_wp[lo - 1]) else np.full(6, np.nan)
        seg_len = line_m[lo:hi + 1]
        length = float(seg_len.sum())
        K = np.vstack([np.asarray(q0, dtype=float)[None, :], *per_wp[lo:hi + 1]])
        if len(K) < 2 or not np.isfinite(K).all():
            skipped.append(label)
            continue
        # How far along the move by TCP distance, as a person reads "62% along": sample k (1..n) of the n
        # into a waypoint is k / n of the way along the line into it, after the lines before it.
        fracs = np.empty(len(K))
        ik_kernels.move_fractions(seg_len, np.array([len(x) for x in per_wp[lo:hi + 1]], dtype=np.int64), length,
                                  fracs)
        # From the plunge on, the tool tip is meant to be in the object. The linear moves carry their flange
        # poses: the parts on the last link are bounded by the flange's straight travel.
        if not (lo == hi and lo in joint_into):
            linear_rows.append((len(moves), len(K)))
        moves.append([label, K, fracs, lo >= 1, None])
    if linear_rows:
        # The flange poses of every linear move's knots in one FK call.
        flange = kin.fk_batch(np.vstack([moves[m][1] for m, _ in linear_rows])) @ kin.T_tcp_flange
        at = 0
        for m, n in linear_rows:
            moves[m][4] = flange[at:at + n]
            at += n
    if q_retreat_for_home is not None:
        moves.append((f"move {len(moves) + len(skipped)} (retreat -> home)",
                      np.array([q_retreat_for_home, q_current]), np.array([0.0, 1.0]), False, None))
    problems, clearances = check_moves(cc, moves)
    if skipped:
        problems.append(f"{', '.join(skipped)}: not checked, part of the move has no IK solution")
    ok_detail = "minimum clearance " + "; ".join(f"{c.move} {clearance_words(c)}" for c in clearances)
    return _check("collision", problems, ok_detail), clearances
