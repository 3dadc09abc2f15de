"""Collision and clearance of the arm along its moves: coal distance queries through Pinocchio's
``GeometryModel``. Nothing here moves anything.

Pairs checked: every arm link and tool part against every cell part (table, camera and its mount,
obstacles); the arm's links against the object's box, the tool against the box shrunk by the clearance
(the tool may come to the surface, not into it), except the tool tip during the moves that cut;
arm links against each other when they are not neighbours on the chain (the base with the shoulder, a
link with the next one, and the three wrists among themselves are built not to meet).

A move is a joint path (knots ``(N, 6)`` rad, straight in joint space between knots). It is checked along
its whole length by conservative advancement, pair group by pair group: the pairs are grouped by the part
that moves and the link it moves against (the base frame for the cell), and each group is measured again
only where its parts may have come ``max(min_clearance_m, gap)`` closer, gap being the group's closest
distance minus the clearance. How far a part can move against the other is bounded by the joints between
them: each joint's turn times its lever arm (the longest reach of the chain from that joint to the part).
For a linear move (``flange_poses`` given) the parts on the last link (wrist 3 and the tool) move rigidly
with the flange along the controller's straight line: their motion is bounded by the flange's travel and
turn. So nothing comes within ``min_clearance_m`` unseen between two checks, and no point moves more than
``min_clearance_m`` between checks once the arm is that close to something; groups far from everything
are measured a few times per move, the close ones often.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from robot import ik_kernels
from robot.cell_geometry import Part

#: Chain indices of the wrists; the wrists are designed not to reach one another.
_WRIST_INDICES = (4, 5, 6)
#: A joint path is bounded piece by piece, each turning no joint more than this (rad).
_PIECE_RAD = 0.05
#: The groups of parts that move with the joints (the base, among the arm's links, stands still).
_MOVING = ("arm", "tool", "tool_tip")
#: The two axes other than axis k, for a box's cross-section across its longest axis k.
_OTHER_AXES = (np.array([1, 2]), np.array([0, 2]), np.array([0, 1]))
_EYE3, _EYE4 = np.eye(3), np.eye(4)


@dataclass
class Clearance:
    """The closest approach along one move.

    move        : the move's label, e.g. ``move 0 (current -> approach)``.
    distance_m  : the smallest distance found between a checked pair, metres (negative: overlapping).
    fraction    : how far along the move that was, 0..1.
    link, other : the two parts' link names (``other`` is an obstacle, a cell part or another link).
    other_group : the other part's group (cell, object, arm, tool).
    n_checked   : configurations checked along the move.
    credit_m    : the clearance the pair is allowed to use up (the tool at the object: all of it).
    to_cell     : for a whole move, its closest approach to the cell (table, camera, object, obstacles) alone;
    to_self     : and between the arm's own parts (links, tool) alone; None where no such pair is checked.
    """

    move: str
    distance_m: float
    fraction: float
    link: str
    other: str
    other_group: str
    n_checked: int
    credit_m: float = 0.0
    ok: bool = True
    to_cell: Clearance | None = None
    to_self: Clearance | None = None

    @property
    def clearance_m(self) -> float:
        """The closest approach itself, metres (negative: overlapping)."""
        return self.distance_m - self.credit_m

    def message(self) -> str:
        """``move 0 (current -> approach), 62% along: forearm_link within 4 mm of obstacle "camera_mount"``."""
        return f"{self.move}, {self.fraction * 100:.0f}% along: {self.describe()}"

    def describe(self) -> str:
        """``forearm_link within 4 mm of obstacle "camera_mount"`` / ``... overlaps ... by 3 mm``."""
        what = {"cell": "obstacle", "arm": "link", "tool": "link", "tool_tip": "link"}
        other = ("the object" if self.other_group in ("object", "object_tool")
                 else f'{what[self.other_group]} "{self.other}"')
        if self.clearance_m < 0:
            return f"{self.link} overlaps {other} by {-self.clearance_m * 1000:.0f} mm"
        return f"{self.link} within {self.clearance_m * 1000:.0f} mm of {other}"


def _radial_extent_m(part: Part) -> float:
    """The farthest point of ``part`` from the z axis of its joint's frame (its own joint's axis), metres."""
    T = part.T_joint_part
    if part.kind == "box":
        hx, hy, hz = (0.5 * v for v in part.size_m)
        corners = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        P = corners @ T[:3, :3].T + T[:3, 3]
        return float(np.hypot(P[:, 0], P[:, 1]).max())
    r, length = part.size_m
    ends = np.array([[0.0, 0.0, -0.5 * length], [0.0, 0.0, 0.5 * length]]) @ T[:3, :3].T + T[:3, 3]
    # A capsule's or cylinder's points lie within r of its axis segment.
    return float(np.hypot(ends[:, 0], ends[:, 1]).max()) + r


def _coal_shape(part: Part):
    if part.kind == "halfspace":
        # Solid where z <= the top face, in the part's frame (the slab's centre).
        return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.5 * part.size_m[2])
    if part.kind == "box":
        return coal.Box(*part.size_m)
    r, length = part.size_m
    return coal.Capsule(r, length) if part.kind == "capsule" else coal.Cylinder(r, length)


def _paired(a: Part, b: Part) -> bool:
    """Whether a and b are checked against each other at all."""
    moving = _MOVING
    if a.group not in moving and b.group not in moving:
        return False
    if a.joint == 0 and b.joint == 0:
        # Both fixed (the base and the cell): no motion changes their distance.
        return False
    if a.group not in moving or b.group not in moving:
        fixed = a if a.group not in moving else b
        mover = b if fixed is a else a
        if fixed.group in ("object", "object_tool"):
            return (fixed.group == "object") == (mover.group == "arm")
        # The base and the shoulder stand on the table; the cut's tip-in-object is decided per move.
        return not (fixed.name == "table" and mover.index in (0, 1))
    if abs(a.index - b.index) < 2:
        return False
    # Wrist 2 turns in the plane of joint 4's axis d4 out from the forearm's plane: their distance never
    # drops below d4 - elbow-to-wrist offset minus the radii (26 mm on a UR5e), so they cannot meet.
    if {a.index, b.index} == {3, 5}:
        return False
    return not (a.index in _WRIST_INDICES and b.index in _WRIST_INDICES)


@dataclass
class _Group:
    """Pairs of :meth:`CellCollision.check_path` measured together: one moving part against the parts on one
    other joint (0: the cell and the base).

    pairs : pair indices.   lever : (6,) m per rad of each joint, bounding how fast the two sides close in.
    flange_arm : for a part on the last link against the cell, the distance (m) from the flange origin to
    its farthest point, else None."""

    pairs: list[int]
    lever: np.ndarray
    flange_arm: float | None


class CellCollision:
    """The parts as one Pinocchio ``GeometryModel`` on the arm's model, with the pairs to check.

    pin_model    : the arm's ``pinocchio.Model`` (e.g. ``URKinematics.pin_model``).
    parts        : arm, tool and cell parts (:mod:`robot.cell_geometry`); names must be unique.
    min_clearance_m : a pair closer than this fails a move.
    """

    def __init__(self, pin_model, parts: list[Part], min_clearance_m: float) -> None:
        names = [p.name for p in parts]
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ValueError(f"collision parts: the name {dup!r} is used twice")
        self.parts = list(parts)
        self.min_clearance_m = float(min_clearance_m)
        self.pin_model = pin_model
        self.pin_data = pin_model.createData()
        self.geom_model = pin.GeometryModel()
        for p in parts:
            T = p.T_joint_part
            self.geom_model.addGeometryObject(
                pin.GeometryObject(p.name, p.joint, pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()), _coal_shape(p)))
        pairs = []
        for i in range(len(parts)):
            for j in range(i + 1, len(parts)):
                if _paired(parts[i], parts[j]):
                    self.geom_model.addCollisionPair(pin.CollisionPair(i, j))
                    pairs.append((i, j))
        self.pairs = pairs
        # Every pair active, for distances(); the groups of check_path have their own data.
        self.geom_data = pin.GeometryData(self.geom_model)
        self._results = self.geom_data.distanceResults  # a live view (reading the property copies the vector)
        # The arm's own pairs (a link against a link or the tool; the base among them), reported apart.
        self._own = np.array([parts[i].group in _MOVING and parts[j].group in _MOVING for i, j in pairs], dtype=bool)
        # The tip may be inside the object while it cuts: those pairs are left out of the cutting moves.
        self._tip_object = np.array([{parts[i].group, parts[j].group} == {"tool_tip", "object_tool"}
                                     for i, j in pairs], dtype=bool)
        # Lever arm of each joint: the farthest any part downstream of it can be from its axis (metres).
        self._lever_m = self._levers()
        # The object's box and its shrunk copy for the tool, moved to each frame's object.
        self._object_parts = [i for i, p in enumerate(parts) if p.group in ("object", "object_tool")]
        self._build_groups()
        self.n_evaluations = 0

    def _chain_lever_m(self, k: int, part: Part) -> float:
        """Bound (m) on the distance from joint k's axis (1..6) to any point of ``part`` (on joint >= k): the
        chain's reach from joint k to the part's joint plus the part's extent; for the part's own joint the
        exact distance from that joint's axis (fixed in the part's frame) to the part's farthest point."""
        if k == part.joint:
            return _radial_extent_m(part)
        m = self.pin_model
        chain = sum(float(np.linalg.norm(m.jointPlacements[j].translation)) for j in range(k + 1, part.joint + 1))
        return chain + part.extent_m

    def _round_about_joint_1(self, part: Part) -> bool:
        """Whether the fixed ``part`` is symmetric about joint 1's axis (a half-space whose normal is the axis,
        a cylinder or capsule on the axis), so that turning joint 1 leaves every distance to it as it was."""
        if part.joint != 0 or self.pin_model.njoints < 2:
            return False
        J1 = self.pin_model.jointPlacements[1]
        axis, origin = J1.rotation[:, 2], J1.translation
        T = part.T_joint_part
        along = float(np.linalg.norm(np.cross(T[:3, 2], axis))) < 1e-12
        if part.kind == "halfspace":
            return along
        if part.kind in ("cylinder", "capsule"):
            return along and float(np.linalg.norm(np.cross(T[:3, 3] - origin, axis))) < 1e-12
        return False

    def _build_groups(self) -> None:
        """The pair groups of :meth:`check_path` (:class:`_Group`): one per moving part and the joint of the
        parts it is checked against (0 for the cell and the base): one query measures them all."""
        keys: dict[tuple[int, int], list[int]] = {}
        for k, (i, j) in enumerate(self.pairs):
            a, b = (i, j) if self.parts[i].joint <= self.parts[j].joint else (j, i)
            keys.setdefault((b, self.parts[a].joint), []).append(k)
        d6 = float(np.linalg.norm(self.pin_model.jointPlacements[6].translation)) if self.pin_model.njoints > 6 else 0.0
        self._groups: list[_Group] = []
        mask, moving = [], []
        for (b, ja), ks in keys.items():
            part = self.parts[b]
            # A turn of joint 1 carries the part round an axis every part it is checked against here is
            # symmetric about (the base's cylinder, the table): their distances stay as they were.
            others = [self.parts[i if i != b else j] for i, j in (self.pairs[k] for k in ks)]
            first = 2 if ja == 0 and all(self._round_about_joint_1(o) for o in others) else ja + 1
            lever = np.zeros(6)
            for k in range(first, part.joint + 1):
                lever[k - 1] = self._chain_lever_m(k, part)
            # Parts on the last link, against the cell: rigid with the flange, bounded by its travel and turn
            # (distance from the flange origin to the part's farthest point).
            flange_arm = None
            if ja == 0 and part.joint == 6:
                c = part.T_joint_part[:3, 3] - np.array([0.0, 0.0, d6])
                flange_arm = float(np.linalg.norm(c)) + part.extent_m - float(np.linalg.norm(part.T_joint_part[:3, 3]))
            self._groups.append(_Group(ks, lever, flange_arm))
            mask.append([first <= k <= part.joint for k in range(1, 7)])
            moving.append(b)
        self._group_lever = np.ascontiguousarray([g.lever for g in self._groups], dtype=float).reshape(-1, 6)
        # For the bounds along a joint path (:meth:`_path_bounds`): each group's moving part (its joint, its
        # centre in that joint's frame, the radius about that centre holding all of it) and its joints.
        self._g_mask = np.array(mask, dtype=bool).reshape(-1, 6)
        self._g_joint = np.array([self.parts[b].joint for b in moving], dtype=np.int64)
        self._g_centre = np.ascontiguousarray([self.parts[b].T_joint_part[:3, 3] for b in moving],
                                              dtype=float).reshape(-1, 3)
        self._g_radius = np.array([self.parts[b].extent_m - float(np.linalg.norm(self.parts[b].T_joint_part[:3, 3]))
                                   for b in moving])
        self._placements = np.ascontiguousarray(
            [self.pin_model.jointPlacements[k].homogeneous for k in range(1, self.pin_model.njoints)], dtype=float)
        self._flange_groups = np.array([g for g, grp in enumerate(self._groups) if grp.flange_arm is not None],
                                       dtype=int)
        self._flange_arms = np.array([self._groups[g].flange_arm for g in self._flange_groups], dtype=float)
        # For the lower bounds of check_path (:func:`robot.ik_kernels.schedule_checks`): the parts' shapes,
        # the pairs, which pairs each move checks (the cutting moves leave out the tool tip against the
        # object) and the groups' pairs.
        n_parts = len(self.parts)
        self._p_joint = np.array([p.joint for p in self.parts], dtype=np.int64)
        self._p_T = np.zeros((n_parts, 4, 4))
        self._p_kind = np.zeros(n_parts, dtype=np.int64)
        self._p_axis = np.zeros(n_parts, dtype=np.int64)
        self._p_half = np.zeros(n_parts)
        self._p_radius = np.zeros(n_parts)
        self._p_h = np.zeros((n_parts, 3))
        for i in range(n_parts):
            self._set_part_shape(i)
        self._pair_a = np.array([i for i, _ in self.pairs], dtype=np.int64)
        self._pair_b = np.array([j for _, j in self.pairs], dtype=np.int64)
        self._pair_on = {False: np.ones(len(self.pairs), dtype=bool), True: ~self._tip_object}
        self._any_pair_on = {k: bool(v.any()) for k, v in self._pair_on.items()}
        self._g_ptr = np.cumsum([0] + [len(g.pairs) for g in self._groups]).astype(np.int64)
        self._g_pairs = np.array([k for g in self._groups for k in g.pairs], dtype=np.int64)
        self._own_i = self._own.astype(np.int64)

    def _set_part_shape(self, i: int) -> None:
        """Part ``i``'s entry in the lower bounds' arrays: its placement on its joint and its shape (a
        capsule or cylinder: its axis segment and radius; a box: its half extents and the capsule holding
        it, along its longest axis; a half-space: its top face's height)."""
        p = self.parts[i]
        self._p_T[i] = p.T_joint_part
        if p.kind in ("capsule", "cylinder"):
            r, length = p.size_m
            self._p_kind[i] = ik_kernels.SEGMENT if p.kind == "capsule" else ik_kernels.CYLINDER
            self._p_axis[i] = 2
            self._p_half[i], self._p_radius[i] = 0.5 * length, r
            self._p_h[i] = 0.0
            return
        h = 0.5 * np.asarray(p.size_m, dtype=float)
        self._p_h[i] = h
        if p.kind == "halfspace":
            self._p_kind[i], self._p_axis[i], self._p_half[i], self._p_radius[i] = ik_kernels.HALFSPACE, 2, 0.0, 0.0
            return
        k = int(h.argmax())
        self._p_kind[i], self._p_axis[i], self._p_half[i] = ik_kernels.BOX, k, float(h[k])
        self._p_radius[i] = float(np.linalg.norm(h[_OTHER_AXES[k]]))

    def set_object_box(self, min_m, max_m) -> None:
        """Move the object's box (parts ``object`` and ``object:tool``) to (min (3,), max (3,)), base frame,
        metres, without rebuilding the model: the same cell with the next frame's object."""
        lo, hi = np.asarray(min_m, dtype=float), np.asarray(max_m, dtype=float)
        c = self.min_clearance_m
        centre_m = 0.5 * (lo + hi)
        centre = pin.SE3(_EYE3, centre_m)
        objects = self.geom_model.geometryObjects
        for i in self._object_parts:
            p = self.parts[i]
            size = hi - lo if p.group == "object" else np.maximum(hi - lo - 2 * c, 1e-4)
            g = objects[i]
            g.geometry.halfSide = 0.5 * size
            g.placement = centre
            T = _EYE4.copy()
            T[:3, 3] = centre_m
            self.parts[i] = Part(p.name, p.link, p.kind, tuple(size.tolist()), p.joint, T, p.group, p.index,
                                 p.credit_m)
            self._set_part_shape(i)

    def _levers(self) -> np.ndarray:
        """(6,) for joint k, a bound on the distance from joint k's origin to any point riding on it."""
        m = self.pin_model
        lever = np.zeros(6)
        for k in range(1, 7):
            chain = 0.0
            best = 0.0
            # Joint origins downstream are at fixed offsets: sum them along the chain.
            for j in range(k, 7):
                if j > k:
                    chain += float(np.linalg.norm(m.jointPlacements[j].translation))
                for p in self.parts:
                    if p.joint == j:
                        best = max(best, chain + p.extent_m)
            lever[k - 1] = best
        return lever

    def motion_bound_m(self, q0: np.ndarray, q1: np.ndarray) -> float:
        """A bound (m) on how far any point of any part moves on the straight joint path q0 -> q1."""
        return float(np.abs(np.asarray(q1) - np.asarray(q0)) @ self._lever_m)

    def distances(self, q: np.ndarray) -> np.ndarray:
        """(P,) distance of every checked pair at joints ``q`` (6,) rad, metres (negative: overlapping)."""
        pin.computeDistances(self.pin_model, self.pin_data, self.geom_model, self.geom_data, np.asarray(q, dtype=float))
        return np.array([self._results[k].min_distance for k in range(len(self.pairs))])

    def _path_bounds(self, Q: np.ndarray) -> np.ndarray:
        """(N - 1, G) per piece of the straight joint path through ``Q`` (N, 6) rad and per group, a bound
        (m) on how far its moving part moves against the other side (:func:`robot.ik_kernels.path_bounds`:
        the lever arms taken from where the arm is at each piece's start)."""
        if self._placements.shape[0] != 6:
            return np.abs(np.diff(Q, axis=0)) @ self._group_lever.T
        return ik_kernels.path_bounds(np.ascontiguousarray(Q, dtype=float), self._placements, self._g_joint,
                                      self._g_centre, self._g_radius, self._g_mask, self._group_lever)

    def check_path(self, q_knots: np.ndarray, fractions: np.ndarray, move: str,
                   tip_may_enter_object: bool = False, flange_poses: np.ndarray | None = None) -> Clearance:
        """The closest approach along the joint path through ``q_knots`` (N, 6) rad, straight between knots,
        with the closest approach to the cell and between the arm's own parts in ``to_cell`` / ``to_self``.

        fractions : (N,) how far along the move each knot is (0..1), for the report.
        tip_may_enter_object : the cutting moves, where the tool tip is meant to be in the object.
        flange_poses : (N, 4, 4) ``T_base_flange`` at the knots of a linear move (the controller drives the
                   flange along the straight line between them), None for a joint move.
        """
        Q = np.asarray(q_knots, dtype=float).reshape(-1, 6)
        F = np.asarray(fractions, dtype=float).reshape(-1)
        c = self.min_clearance_m
        best = [Clearance(move, np.inf, 0.0, "", "", "cell", 0), Clearance(move, np.inf, 0.0, "", "", "arm", 0)]
        pair_on = self._pair_on[bool(tip_may_enter_object)]
        if not self._any_pair_on[bool(tip_may_enter_object)]:
            return self._summary(best, 0)
        flange = (np.zeros((0, 4, 4)) if flange_poses is None
                  else np.ascontiguousarray(flange_poses, dtype=float).reshape(len(Q), 4, 4))
        # The move's joint path and its motion bounds, where to ask coal along it (conservative advancement
        # on lower bounds), all in one compiled call; then coal at the records that can matter, nearest
        # first: a record whose bound is above the clearance and above the least distance coal has found for
        # its kind (the cell, the arm's own) cannot change the report.
        Qc, Fc, cfg_t, rec_cfg, rec_pair, rec_lb, n_cell = ik_kernels.check_schedule(
            np.ascontiguousarray(Q), np.ascontiguousarray(F), flange, _PIECE_RAD, self._placements, self._g_joint,
            self._g_centre, self._g_radius, self._g_mask, self._group_lever, self._flange_groups, self._flange_arms,
            self._p_joint, self._p_T, self._p_kind, self._p_axis, self._p_half, self._p_radius, self._p_h,
            self._pair_a, self._pair_b, pair_on, self._own_i, self._g_ptr, self._g_pairs, c)
        model, data, gm, gd = self.pin_model, self.pin_data, self.geom_model, self.geom_data
        placed = -1
        n_eval = 0
        lbs, cfgs, prs = rec_lb.tolist(), rec_cfg.tolist(), rec_pair.tolist()
        for kind, (lo, hi) in enumerate(((0, n_cell), (n_cell, len(lbs)))):
            for r in range(lo, hi):
                lb, ci, p = lbs[r], cfgs[r], prs[r]
                if lb > c and lb > best[kind].distance_m:
                    break
                if ci != placed:
                    pin.updateGeometryPlacements(model, data, gm, gd, Qc[ci])
                    placed = ci
                n_eval += 1
                d = pin.computeDistance(gm, gd, p).min_distance
                if d < best[kind].distance_m:
                    best[kind] = self._clearance(move, d, float(Fc[ci]), p)
        self.n_evaluations += n_eval
        return self._summary(best, len(cfg_t))

    def _summary(self, best: list[Clearance], n_checked: int) -> Clearance:
        """The move's closest approach (the nearer of the cell's and the arm's own), with both attached."""
        kept = []
        for b in best:
            b.n_checked = n_checked
            b.ok = bool(b.distance_m >= self.min_clearance_m)
            kept.append(b if b.link else None)
        to_cell, to_self = kept
        near = min(best, key=lambda b: b.distance_m)
        return Clearance(near.move, near.distance_m, near.fraction, near.link, near.other, near.other_group,
                         n_checked, near.credit_m, all(b.ok for b in best), to_cell, to_self)

    def _clearance(self, move: str, d: float, frac: float, pair: int) -> Clearance:
        a, b = self.pairs[pair]
        pa, pb = self.parts[a], self.parts[b]
        if pa.group in ("cell", "object", "object_tool"):
            pa, pb = pb, pa
        return Clearance(move, float(d), float(frac), pa.link, pb.link, pb.group, 0, pa.credit_m + pb.credit_m)


def check_moves(cc: CellCollision, moves: list[tuple]) -> tuple[list[str], list[Clearance]]:
    """Check every move (label, knots (N, 6) rad, fractions (N,), cutting[, flange poses (N, 4, 4) of a
    linear move]) along its whole length. Returns the failures (one line each, naming the move, how far
    along, the link and the obstacle) and the closest approach of every move."""
    problems, clearances = [], []
    for label, knots, fractions, cutting, *linear in moves:
        c = cc.check_path(knots, fractions, label, tip_may_enter_object=cutting,
                          flange_poses=linear[0] if linear else None)
        clearances.append(c)
        problems.extend(x.message() for x in (c.to_cell, c.to_self) if x is not None and not x.ok)
    return problems, clearances
