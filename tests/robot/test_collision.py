"""The arm, its tool and the cell as coal geometry: scenes built so that the collision is known, each failing
with the link and the obstacle named, and passing once the obstacle is moved away."""

import numpy as np
import pinocchio as pin
import pytest

from deftrack.core.transforms import look_at, make_transform
from robot import ik_kernels
from robot.cell_geometry import arm_parts, cell_parts
from robot.collision import CellCollision
from robot.config import ObstacleConfig, RobotConfig, SafetyConfig, TrajectoryConfig
from robot.kinematics import URKinematics
from robot.models import UR_MODEL_PARAMS
from robot.moves import joint_move_knots, linear_move_knots
from robot.trajectory import build_trajectory

ROBOT = RobotConfig()
#: The camera image's downward axis along base -x (the robot's side at the bottom of the image).
DOWN = np.array([-1.0, 0.0, 0.0])
Q_START = np.array(ROBOT.sim_start_joints)


@pytest.fixture(scope="module")
def kin():
    return URKinematics("ur5e", ROBOT.T_flange_tcp)


def _same_config(kin, T, q_like):
    """The IK solution of T in the configuration of q_like (shoulder, elbow, wrist)."""
    sig = kin.signature(q_like)
    return min((q for q in kin.ik_all(T) if kin.signature(q) == sig), key=lambda q: np.abs(q - q_like).max())


def _collision(kin, safety, **cell):
    return CellCollision(kin.pin_model, cell_parts(kin.ur, kin.T_flange_tcp, safety, **cell), safety.min_clearance_m)


def _down(kin):
    return kin.fk_tcp(Q_START)[:3, :3]


def test_start_pose_is_clear_of_table_and_itself(kin):
    cc = _collision(kin, SafetyConfig())
    d = cc.distances(Q_START)
    assert d.min() > SafetyConfig().min_clearance_m


@pytest.mark.parametrize("model", list(UR_MODEL_PARAMS))
def test_every_model_has_its_links(model):
    names = [p.name for p in arm_parts(UR_MODEL_PARAMS[model], 0.005)]
    for link in ("base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
                 "wrist_3_link"):
        assert link in names


def test_straight_approach_sweeps_the_forearm_through_the_camera_mount(kin):
    """The arm sweeps across in front of the base (TCP y -0.35 -> +0.35 at x 0.45, 0.25 m up); the eye-to-hand
    camera's stand is a post at (0.28, 0) reaching up to the camera 0.8 m above the table."""
    down = _down(kin)
    q_now = _same_config(kin, make_transform(down, [0.45, -0.35, 0.25]), Q_START)
    knots = linear_move_knots(kin, q_now, make_transform(down, [0.45, 0.35, 0.25]), 0.005)
    results = {}
    for xy in ((0.28, 0.0), (-0.5, -0.5)):
        safety = SafetyConfig(camera_mount_xy_m=xy)
        T_base_camera = look_at(np.array([xy[0], xy[1], 0.8]), np.array([0.45, 0.0, 0.0]), DOWN)
        results[xy] = _collision(kin, safety, T_base_camera=T_base_camera).check_path(
            *knots, "move 0 (current -> approach)")
    hit, clear = results[(0.28, 0.0)], results[(-0.5, -0.5)]
    assert not hit.ok
    assert (hit.link, hit.other) == ("forearm_link", "camera_mount")
    msg = hit.message()
    assert msg.startswith("move 0 (current -> approach), ") and 'forearm_link overlaps obstacle "camera_mount"' in msg
    # The mount is on the line y = 0, the middle of the sweep (the forearm reaches it before the TCP does).
    assert 0.3 < hit.fraction < 0.8
    assert clear.ok and clear.clearance_m >= SafetyConfig().min_clearance_m


def test_elbow_dips_under_the_table_on_a_low_far_target(kin):
    """TCP 5 cm above the table 0.76 m out: elbow down, the upper arm runs through the table top; the same
    posture with the table 0.4 m lower (an arm on a pedestal) is clear."""
    T = make_transform(_down(kin), [0.75, 0.1, 0.05])
    q_elbow_down = next(q for q in kin.ik_all(T) if kin.signature(q).shoulder > 0 and kin.signature(q).elbow < 0)
    q_start = q_elbow_down + np.array([0.0, -0.1, 0.1, 0.0, 0.0, 0.0])
    knots = joint_move_knots(q_start, q_elbow_down)
    hit = _collision(kin, SafetyConfig()).check_path(*knots, "move 0 (current -> approach)")
    assert not hit.ok
    assert hit.link == "upper_arm_link" and hit.other == "table"
    assert hit.clearance_m < -0.03  # tens of millimetres into the table, not a grazing touch
    clear = _collision(kin, SafetyConfig(table_z_m=-0.4)).check_path(*knots, "move 0 (current -> approach)")
    assert clear.ok, clear.message()


def test_tool_shank_hits_the_object_when_the_cut_starts_at_its_edge(kin):
    """A 12 x 8 x 4 cm object; the cut starts on its top at the +x edge and runs 6 cm in, the tool tipped
    30 deg in over the object at the start (the surface normal there leans back over the edge). A blade
    with a 15 mm tip, cut 10 mm deep: on the plunge the shank comes down onto the object's edge. With the
    object 1 cm nearer the base the start lies 1 cm off its edge and the same plunge is clear of it.
    (A straight tool held within 35 deg of vertical meets an object's side only like this, leaning over
    the edge: its tip is the lowest part, and the tip may be in the object while it cuts.)"""
    kin15 = URKinematics("ur5e", ROBOT.T_flange_tcp)
    blade = SafetyConfig(tool_tip_length_m=0.015)
    xs = np.linspace(0.51, 0.45, 13)
    P = np.column_stack([xs, np.zeros(13), np.full(13, 0.04)])
    N = np.tile([0.0, 0.0, 1.0], (13, 1))
    t = np.radians(-30.0)
    N[:2] = [np.sin(t), 0.0, np.cos(t)]
    traj = build_trajectory(P, N, TrajectoryConfig(tool_x="base_y", cut_depth_m=0.01))
    q_approach = _same_config(kin15, traj.matrices[0], Q_START)
    plunge = linear_move_knots(kin15, q_approach, traj.matrices[1], 0.005)
    out = {}
    for name, box in (("edge", ((0.39, -0.04, 0.0), (0.51, 0.04, 0.04))),
                      ("moved", ((0.38, -0.04, 0.0), (0.50, 0.04, 0.04)))):
        cc = _collision(kin15, blade, object_box_m=(np.array(box[0]), np.array(box[1])))
        out[name] = cc.check_path(*plunge, "move 1 (approach -> start)", tip_may_enter_object=True)
    hit = out["edge"]
    assert not hit.ok
    assert hit.link == "tool_shank" and hit.other == "object"
    assert "tool_shank overlaps the object" in hit.message()
    assert out["moved"].ok, out["moved"].message()


def test_tip_may_enter_the_object_only_while_cutting(kin):
    """The plunge takes the tip 10 mm into the object: fine while cutting, a collision in any other move."""
    P = np.column_stack([np.linspace(0.47, 0.43, 9), np.zeros(9), np.full(9, 0.04)])
    traj = build_trajectory(P, np.tile([0.0, 0.0, 1.0], (9, 1)), TrajectoryConfig(tool_x="base_y"))
    box = (np.array([0.39, -0.04, 0.0]), np.array([0.51, 0.04, 0.04]))
    cc = _collision(kin, SafetyConfig(), object_box_m=box)
    q_approach = _same_config(kin, traj.matrices[0], Q_START)
    plunge = linear_move_knots(kin, q_approach, traj.matrices[1], 0.005)
    assert cc.check_path(*plunge, "move 1 (approach -> start)", tip_may_enter_object=True).ok
    other = cc.check_path(*plunge, "move 1 (approach -> start)", tip_may_enter_object=False)
    assert not other.ok and other.link == "tool_tip" and other.other == "object"
    assert other.clearance_m == pytest.approx(-0.01, abs=0.002)


def test_wrist_self_collision(kin):
    """Closing the elbow to 2.4 rad with wrist 1 at 0 folds the tool into the upper arm; with wrist 1 at
    the start's -1.66 rad the tool stays clear of it."""
    cc = _collision(kin, SafetyConfig())
    folded = Q_START.copy()
    folded[2], folded[3] = 2.4, 0.0
    hit = cc.check_path(*joint_move_knots(Q_START, folded), "move 0 (current -> approach)")
    assert not hit.ok
    pair = {hit.link, hit.other}
    assert "upper_arm_link" in pair and pair & {"tool_holder", "tool_shank", "tool_tip"}
    assert 'link "' in hit.message()
    clear_target = Q_START.copy()
    clear_target[2] = 2.4
    clear = cc.check_path(*joint_move_knots(Q_START, clear_target), "move 0 (current -> approach)")
    assert clear.ok, clear.message()


def test_obstacle_from_config(kin):
    """A fixture box from ``safety.obstacles`` under the TCP: the descent onto the approach hits it."""
    down = _down(kin)
    knots = linear_move_knots(kin, Q_START, make_transform(down, [0.45, 0.0, 0.09]), 0.005)
    here = ObstacleConfig(name="fixture", shape="box", center_m=(0.45, 0.0, 0.2), size_m=(0.1, 0.1, 0.02))
    away = ObstacleConfig(name="fixture", shape="cylinder", center_m=(-0.4, 0.4, 0.2), size_m=(0.1, 0.1, 0.4))
    hit = _collision(kin, SafetyConfig(obstacles=(here,))).check_path(*knots, "move 0 (current -> approach)")
    assert not hit.ok and hit.other == "fixture" and hit.link.startswith("tool_")
    assert 'obstacle "fixture"' in hit.message()
    # The TCP starts 0.30 m up and the box's top is at 0.21 m: the tip reaches it 0.09 / 0.21 of the way
    # down; the deepest overlap (what is reported) comes after that.
    assert 0.09 / 0.21 - 0.02 < hit.fraction <= 1.0
    clear = _collision(kin, SafetyConfig(obstacles=(away,))).check_path(*knots, "move 0 (current -> approach)")
    assert clear.ok, clear.message()


def test_checked_samples_miss_nothing_a_dense_walk_finds(kin):
    """Against a dense walk (every 1/2000 of the move), the checked samples report a minimum no more than
    the clearance above the true one, and fail whenever the dense walk comes closer than the clearance."""
    safety = SafetyConfig(camera_mount_xy_m=(0.28, 0.0))
    T_base_camera = look_at(np.array([0.28, 0.0, 0.8]), np.array([0.45, 0.0, 0.0]), DOWN)
    cc = _collision(kin, safety, T_base_camera=T_base_camera)
    q_far = Q_START + np.array([1.2, 0.3, -0.4, 0.5, 0.6, 0.7])
    for q0, q1 in ((Q_START, q_far), (q_far, Q_START + np.array([-0.6, 0.0, 0.0, 0.0, 0.0, 0.0]))):
        c = cc.check_path(*joint_move_knots(q0, q1), "m")
        dense = min(cc.distances(q0 + u * (q1 - q0)).min() for u in np.linspace(0.0, 1.0, 2001))
        assert c.distance_m >= dense - 1e-9
        assert c.distance_m <= dense + safety.min_clearance_m
        assert c.ok == (dense >= safety.min_clearance_m) or (not c.ok and dense < 2 * safety.min_clearance_m)
        assert c.n_checked < 2001


def test_duplicate_obstacle_names_are_refused():
    a = ObstacleConfig(name="post", center_m=(0.3, 0.3, 0.1))
    with pytest.raises(ValueError, match="'post' is used twice"):
        SafetyConfig(obstacles=(a, a))
    with pytest.raises(ValueError, match="name"):
        ObstacleConfig(name="")


def _surface_points(part) -> np.ndarray:
    """(K, 3) points of ``part``'s surface in its joint's frame where a rigid motion moves it farthest: a
    point's displacement is convex in the point, so its largest over a convex part is at the extreme points
    (a box's corners, a cylinder's rim circles, a capsule's end spheres, the last two sampled finely)."""
    if part.kind == "box":
        h = 0.5 * np.array(part.size_m)
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    else:
        r, length = part.size_m
        if part.kind == "cylinder":
            a = np.linspace(0.0, 2 * np.pi, 64, endpoint=False)
            ring = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)])
            local = np.vstack([ring + [0.0, 0.0, z] for z in (-0.5 * length, 0.5 * length)])
        else:
            k = np.arange(400) + 0.5
            polar, azimuth = np.arccos(1 - 2 * k / 400), np.pi * (1 + 5**0.5) * k
            sphere = r * np.column_stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                                          np.cos(polar)])
            local = np.vstack([sphere + [0.0, 0.0, z] for z in (-0.5 * length, 0.5 * length)])
    T = part.T_joint_part
    return local @ T[:3, :3].T + T[:3, 3]


def test_motion_bounds_along_a_joint_path_hold_and_follow_the_arms_reach(kin):
    """Per piece of a joint path, the bound on how far each group's moving part moves (from the lever arms
    taken where the arm is) is never exceeded by any point of the part's surface, measured by Pinocchio at
    201 points along the piece against the other side's frame (the base for the cell), and is tighter than
    the chain's lever arms alone."""
    cc = _collision(kin, SafetyConfig(), T_base_camera=look_at(np.array([0.28, 0.0, 0.8]),
                                                               np.array([0.45, 0.0, 0.0]), DOWN))
    rng = np.random.default_rng(5)
    data = kin.pin_model.createData()
    # Per group: the part that moves (on the later joint of its pairs), its surface points, the other frame.
    movers = []
    for grp in cc._groups:
        a, b = cc.pairs[grp.pairs[0]]
        if cc.parts[a].joint > cc.parts[b].joint:
            a, b = b, a
        movers.append((_surface_points(cc.parts[b]), cc.parts[b].joint, cc.parts[a].joint))
    tighter = []
    for _ in range(6):
        q0 = Q_START + rng.uniform(-1.0, 1.0, 6)
        q1 = q0 + rng.uniform(-0.3, 0.3, 6)
        bound = cc._path_bounds(np.array([q0, q1]))[0]
        lever = np.abs(q1 - q0) @ cc._group_lever.T
        assert np.all(bound <= lever + 1e-12)
        tighter.append(bound.sum() / lever.sum())
        moved = np.zeros(len(bound))
        start = [None] * len(bound)
        for u in np.linspace(0.0, 1.0, 201):
            pin.forwardKinematics(kin.pin_model, data, q0 + u * (q1 - q0))
            for g, (points, joint, other) in enumerate(movers):
                M = data.oMi[other].inverse() * data.oMi[joint]
                here = points @ M.rotation.T + M.translation
                start[g] = here if start[g] is None else start[g]
                moved[g] = max(moved[g], float(np.linalg.norm(here - start[g], axis=1).max()))
        assert np.all(moved <= bound + 1e-9), (moved - bound).max()
    assert np.mean(tighter) < 0.9, np.mean(tighter)


@pytest.mark.parametrize("camera", ["eye_to_hand", "eye_in_hand"])
def test_lower_bounds_never_exceed_coals_distance(kin, camera):
    """The compiled lower bounds that decide where coal is asked (capsules, cylinders, boxes, the table's
    half-space) are never above coal's distance for any checked pair, at 1500 random configurations, and
    are tight where the shapes allow it (capsule to capsule, to a box and to the table: within 0.1 mm)."""
    obstacles = (ObstacleConfig(name="crate", center_m=(0.3, 0.3, 0.1), size_m=(0.2, 0.1, 0.2), yaw_deg=30.0),
                 ObstacleConfig(name="post", shape="cylinder", center_m=(-0.3, 0.3, 0.2), size_m=(0.08, 0.08, 0.4)))
    safety = SafetyConfig(camera_mount_xy_m=(0.28, 0.0), obstacles=obstacles)
    cell = ({"T_base_camera": look_at(np.array([0.28, 0.0, 0.8]), np.array([0.45, 0.0, 0.0]), DOWN)}
            if camera == "eye_to_hand" else {"T_flange_camera": make_transform(np.eye(3), [0.0, 0.07, 0.03])})
    cc = _collision(kin, safety, object_box_m=(np.array([0.35, -0.1, 0.0]), np.array([0.55, 0.1, 0.04])), **cell)
    kinds = {cc.parts[a].kind for a, b in cc.pairs} | {cc.parts[b].kind for a, b in cc.pairs}
    assert kinds == {"capsule", "cylinder", "box", "halfspace"}
    rng = np.random.default_rng(11)
    F, W, S = np.empty((6, 4, 4)), np.empty((len(cc.parts), 4, 4)), np.empty((8, 3))
    worst, tight = -np.inf, 0.0
    for _ in range(1500):
        q = Q_START + rng.uniform(-2.0, 2.0, 6)
        d = cc.distances(q)
        ik_kernels.part_poses(q, cc._placements, cc._p_joint, cc._p_T, F, W)
        for k, (a, b) in enumerate(cc.pairs):
            lb = ik_kernels.pair_lower_bound(a, b, W, cc._p_kind, cc._p_axis, cc._p_half, cc._p_radius, cc._p_h, S)
            worst = max(worst, lb - d[k])
            if d[k] > 0 and {cc.parts[a].kind, cc.parts[b].kind} <= {"capsule", "box", "halfspace"} \
                    and "capsule" in (cc.parts[a].kind, cc.parts[b].kind):
                tight = max(tight, d[k] - lb)
    assert worst <= 0.0, worst
    assert tight < 1e-4, tight


def test_move_bounds_split_joint_moves_and_bound_linear_moves_by_the_flange(kin):
    """The compiled move bounds: a joint move split so no joint turns more than 0.05 rad per piece, through
    its knots, each group's bound the running sum of the per-piece lever-arm bounds; a linear move not
    split, its last link's parts against the cell bounded by the flange's travel plus its turn times their
    reach from the flange wherever that is smaller (the same figures, to 1e-12 m, as that formula in numpy)."""
    cc = _collision(kin, SafetyConfig())
    args = (cc._placements, cc._g_joint, cc._g_centre, cc._g_radius, cc._g_mask, cc._group_lever,
            cc._flange_groups, cc._flange_arms)
    knots = np.array([Q_START, Q_START + [0.3, -0.1, 0.2, 0.0, 0.12, 0.0], Q_START + [0.3, -0.1, 0.2, 0.0, 0.12, 0.01]])
    Q, F, Bt = ik_kernels.move_bounds(knots, np.array([0.0, 0.7, 1.0]), np.zeros((0, 4, 4)), 0.05, *args)
    assert len(Q) == 1 + 6 + 1 and np.abs(np.diff(Q, axis=0)).max() <= 0.05 + 1e-15
    assert np.abs(Q[[0, 6, 7]] - knots).max() < 1e-15 and np.abs(F[[0, 6, 7]] - [0.0, 0.7, 1.0]).max() < 1e-15
    assert np.array_equal(Bt[:, 0], np.zeros(len(cc._groups)))
    assert np.abs(Bt[:, 1:].T - np.cumsum(cc._path_bounds(Q), axis=0)).max() < 1e-12

    T0 = kin.fk_tcp(Q_START)
    T1 = make_transform(T0[:3, :3], T0[:3, 3] + [0.05, -0.04, -0.10])
    knots, fracs = linear_move_knots(kin, Q_START, T1, 0.004)
    Tf = kin.fk_batch(knots) @ kin.T_tcp_flange
    Q, F, Bt = ik_kernels.move_bounds(knots, fracs, np.ascontiguousarray(Tf), 0.05, *args)
    assert np.array_equal(Q, knots) and np.array_equal(F, fracs)
    piece = cc._path_bounds(knots)
    travel = np.linalg.norm(np.diff(Tf[:, :3, 3], axis=0), axis=1)
    Rrel = np.einsum("nji,njk->nik", Tf[:-1, :3, :3], Tf[1:, :3, :3])
    turn = np.arccos(np.clip(0.5 * (np.trace(Rrel, axis1=1, axis2=2) - 1.0), -1.0, 1.0))
    fg = cc._flange_groups
    assert len(fg) > 0
    piece[:, fg] = np.minimum(piece[:, fg], travel[:, None] + turn[:, None] * cc._flange_arms[None, :])
    assert np.abs(Bt[:, 1:].T - np.cumsum(piece, axis=0)).max() < 1e-12
    assert np.all(Bt[fg, -1] < np.cumsum(cc._path_bounds(knots), axis=0)[-1, fg])
