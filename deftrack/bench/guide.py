"""Benchmark: latency from a frame to the first robot command, and the simulator's speed.

    python -m deftrack.bench.guide --repeats 7

For a rendered 640x480 and 1280x720 frame already in memory (the camera's latency is not ours), times
every stage of ``deftrack-guide`` with the default config (joint approach, linear cut and retreat, joint
return home): tracking, the line into the base frame, the trajectory, the safety checks (the reach walk,
i.e. the IK of every sample, and the collision check of the arm and the tool against the table, the
eye-to-hand camera at its calibrated pose, the tracked object's box and the arm itself along every
move), the moves to send, up to the moment the first motion command is handed to the robot backend.
Then how far the batched IK of the checks is from an independent per-pose solve (Pinocchio's damped least
squares) and how well its joints reproduce the poses by Pinocchio's FK, and the simulated robot's speed
relative to real time (from :mod:`robot.bench`). Medians over the repeats; first, the one-off time of
loading the compiled kinematics kernels (:func:`robot.ik_kernels.warm_up`, before any frame).
"""

from __future__ import annotations

import argparse
import statistics
import time

import cv2
import numpy as np

from deftrack.config import Config
from deftrack.guide import kinematics, line_in_base, object_box_base
from deftrack.synthetic.scene import SceneSpec, render
from deftrack.tracker.tracker import Tracker
from robot import ik_kernels
from robot.bench import bench_sim
from robot.kinematics import URKinematics
from robot.motion import sample_line
from robot.plan import executable_moves
from robot.safety import check_trajectory
from robot.sim import SimRobot
from robot.trajectory import build_trajectory

STAGES = ("track", "to_base", "trajectory", "reach_walk", "collision", "checks", "plan", "total")


def bench_latency(width: int, height: int, repeats: int) -> dict[str, float]:
    """Median ms per stage from a frame in memory to the moment the moves are handed to the backend."""
    cfg = Config()
    r = render(SceneSpec(width=width, height=height, groove="line", groove_angle_deg=15.0, groove_depth_m=0.01))
    stages: dict[str, list[float]] = {k: [] for k in STAGES}
    stages["w/o track"] = []
    stages["cpu total"] = []
    T_base_camera = r.truth.T_base_camera
    for _ in range(repeats):
        robot = SimRobot(cfg.robot)
        robot.connect()
        q_now = robot.get_joints()
        c0 = time.process_time()
        t0 = time.perf_counter()
        result = Tracker(cfg.detection, cfg.tracker).track(r.frame)
        t1 = time.perf_counter()
        path_base_m, normals_base = line_in_base(result, T_base_camera)
        t2 = time.perf_counter()
        traj = build_trajectory(path_base_m, normals_base, cfg.trajectory)
        t3 = time.perf_counter()
        kin = kinematics(cfg.robot.model, cfg.robot.T_flange_tcp)
        box = object_box_base(result, T_base_camera, path_base_m, cfg.safety.table_z_m)
        report = check_trajectory(traj, kin, cfg.safety, cfg.trajectory, q_now, T_base_camera=T_base_camera,
                                  object_box_m=box)
        t4 = time.perf_counter()
        if not report.ok:
            raise RuntimeError(f"benchmark trajectory failed its checks:\n{report.to_text()}")
        moves = executable_moves(traj, report, cfg.trajectory, kin)
        t5 = time.perf_counter()
        # The process's own CPU time over the same span: what other processes on the machine do not inflate.
        stages["cpu total"].append((time.process_time() - c0) * 1e3)
        stages["track"].append((t1 - t0) * 1e3)
        stages["to_base"].append((t2 - t1) * 1e3)
        stages["trajectory"].append((t3 - t2) * 1e3)
        stages["reach_walk"].append(report.timings_ms["reach_walk"])
        stages["collision"].append(report.timings_ms["collision"])
        stages["checks"].append((t4 - t3) * 1e3)
        stages["plan"].append((t5 - t4) * 1e3)
        stages["total"].append((t5 - t0) * 1e3)
        stages["w/o track"].append((t5 - t1) * 1e3)
        del moves
        robot.disconnect()
    return {k: statistics.median(v) for k, v in stages.items()}


def batched_ik_difference(repeats: int) -> dict[str, float]:
    """The reach walk's batched closed-form IK (:meth:`URKinematics.ik_path`) on the samples of the default
    cut's moves against a solve that shares none of its code: Pinocchio's damped least squares on its own
    FK and Jacobian (:meth:`URKinematics.refine`), each sample from the previous sample's answer (the
    start joints for the first), run until it converges. Returns the largest joint difference (rad), the
    worst pose error of the batched joints by Pinocchio's FK (m, rad) and the median time of each (ms)."""
    cfg = Config()
    kin = URKinematics(cfg.robot.model, cfg.robot.T_flange_tcp)
    q0 = np.array(cfg.robot.sim_start_joints)
    P = np.column_stack([np.full(41, 0.45), np.linspace(-0.05, 0.05, 41), np.full(41, 0.04)])
    traj = build_trajectory(P, np.tile([0.0, 0.0, 1.0], (41, 1)), cfg.trajectory)
    poses, T_prev = [], kin.fk_tcp(q0)
    for T in traj.matrices:
        poses += [T_s for _, T_s in sample_line(T_prev, T, cfg.safety.segment_check_step_m)]
        T_prev = T
    t_batch, t_pose = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        batch = kin.ik_path(poses, q0)
        t1 = time.perf_counter()
        independent, q = [], q0
        for T in poses:
            q = kin.refine(T, q, iterations=50)
            independent.append(q)
        t2 = time.perf_counter()
        t_batch.append((t1 - t0) * 1e3)
        t_pose.append((t2 - t1) * 1e3)
    diff = max(float(np.abs(a - b).max()) for a, b in zip(batch, independent, strict=True))
    errors = np.array([kin.pose_error(q, T) for q, T in zip(batch, poses, strict=True)])
    return {"samples": len(poses), "max_diff_rad": diff, "max_pos_err_m": float(errors[:, 0].max()),
            "max_rot_err_rad": float(errors[:, 1].max()), "batch_ms": statistics.median(t_batch),
            "per_pose_ms": statistics.median(t_pose)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deftrack.bench.guide", description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args(argv)
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    ik_kernels.warm_up()
    print(f"compiled kinematics kernels loaded in {(time.perf_counter() - t0) * 1e3:.0f} ms (once per process, "
          "before the first frame)")
    print("frame -> first robot command (ms, median of", args.repeats, "runs, one thread for OpenCV)")
    print(f"{'frame':>10} {'track':>8} {'to base':>8} {'traject.':>9} {'IK walk':>8} {'collis.':>8} {'checks':>7} "
          f"{'moves':>6} {'total':>8} {'w/o track':>9}")
    cpu_totals = []
    for w, h in ((640, 480), (1280, 720)):
        s = bench_latency(w, h, args.repeats)
        cpu_totals.append((f"{w}x{h}", s["cpu total"]))
        print(f"{w}x{h:<6} {s['track']:8.2f} {s['to_base']:8.3f} {s['trajectory']:9.2f} {s['reach_walk']:8.2f} "
              f"{s['collision']:8.2f} {s['checks']:7.2f} {s['plan']:6.2f} {s['total']:8.2f} "
              f"{s['w/o track']:9.2f}")
    print("(checks: every safety check with the reach walk and the collision check in it; moves: the checked "
          "moves to send)")
    print("by the process's own CPU time, frame -> first robot command: "
          + ", ".join(f"{size} {ms:.2f} ms" for size, ms in cpu_totals))
    ik = batched_ik_difference(max(3, args.repeats // 2))
    print(f"batched IK over {ik['samples']} samples: {ik['batch_ms']:.1f} ms; against Pinocchio's damped least "
          f"squares per pose ({ik['per_pose_ms']:.0f} ms): largest joint difference {ik['max_diff_rad']:.1e} rad; "
          f"pose error of the batched joints by Pinocchio's FK {ik['max_pos_err_m']:.1e} m, "
          f"{ik['max_rot_err_rad']:.1e} rad")

    sim = bench_sim(max(3, args.repeats // 2))
    print(f"sim robot: {sim['sim_s']:.2f} s of motion in {sim['wall_s']:.2f} s wall = "
          f"{sim['realtime_ratio']:.1f} x real time ({sim['us_per_step']:.0f} us per 500 Hz step; "
          f"{sim['cpu_realtime_ratio']:.1f} x by its own CPU time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
