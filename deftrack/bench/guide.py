"""Benchmark: latency from a frame to the first robot command, and the simulator's speed.

    python -m deftrack.bench.guide --repeats 7

Times what ``deftrack-guide`` times in its run records (``timings_ms.frame_to_first_command_ms``), with the
guide's own code and the default config (joint approach, linear cut and retreat, joint return home): the
cell's collision model is built before the frame (:func:`deftrack.guide.prepare_cell`) and so is the
simulated robot, connected; then from the frame in memory, its tracking (the tracker's own total, as the
record has it) and :func:`deftrack.guide.plan_for_frame`, everything the guide runs between the frame and
the first command: the robot's joints and TCP, the camera pose, the line into the base frame, the
trajectory, the plausibility checks, the top-face check, the safety checks (the reach walk, i.e. the IK of
every sample, and the collision check of the arm and the tool against the table, the eye-to-hand camera at
its calibrated pose, the tracked object's box and the arm itself along every move) and the moves to send.
Three scenes: a rendered 640x480 and 1280x720 frame, and the bundled demo's last frame
(:func:`deftrack.make_demo.demo_spec`, tracked after the demo's earlier frames as ``deftrack-guide demo``
tracks it, with the demo cell's calibration: the renderer's camera pose).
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

from calibration.calib_file import HandEyeCalibration
from deftrack.config import Config
from deftrack.core.frames import RGBDFrame
from deftrack.guide import GuideRun, plan_for_frame, prepare_cell
from deftrack.make_demo import DEMO_ABSENT_FRAMES, DEMO_FRAMES, DEMO_PRESS_FRAMES, demo_spec
from deftrack.synthetic.scene import SceneSpec, press_sequence, render
from deftrack.tracker.tracker import Tracker
from robot import ik_kernels
from robot.bench import bench_sim
from robot.kinematics import URKinematics
from robot.motion import sample_line
from robot.sim import SimRobot
from robot.trajectory import build_trajectory

#: Printed per scene (ms): ``track`` the tracker's total; ``robot+base`` the joints, TCP, camera pose and
#: the line into the base frame; ``trajectory``, ``checks`` (all of them: plausibility, top face, and the
#: physics with ``reach_walk`` and ``collision`` in it), ``moves``; ``frame_to_first_command`` as the run
#: record computes it (the tracker's own total plus the rest by the clock); ``wall`` the same span by the
#: clock around the whole tracker call.
STAGES = ("track", "robot+base", "trajectory", "reach_walk", "collision", "checks", "moves",
          "frame_to_first_command", "w/o track", "wall", "cpu")


def bench_scene(frames: list[RGBDFrame], T_base_camera: np.ndarray, repeats: int) -> dict[str, float]:
    """Median ms per stage from the last of ``frames`` in memory (the earlier ones tracked first, untimed,
    as the guide tracks a recording up to its chosen frame) to the moment the moves are handed to the
    backend, through the guide's own :func:`deftrack.guide.plan_for_frame`, in an eye-to-hand cell with
    the camera at ``T_base_camera`` (4, 4)."""
    cfg = Config()
    calib = HandEyeCalibration("eye_to_hand", np.asarray(T_base_camera, dtype=float), {"method": "ground truth"})
    T_flange_tcp = cfg.robot.T_flange_tcp
    prepare_cell(cfg, calib, T_flange_tcp)
    stages: dict[str, list[float]] = {k: [] for k in STAGES}
    for _ in range(repeats):
        tracker = Tracker(cfg.detection, cfg.tracker)
        for f in frames[:-1]:
            tracker.track(f)
        robot = SimRobot(cfg.robot)  # built and connected before the frame, as the guide does
        with robot:
            run = GuideRun(source="bench", task=cfg.trajectory.task)
            c0 = time.process_time()
            t0 = time.perf_counter()
            result = tracker.track(frames[-1])
            t_frame = time.perf_counter()
            run.frame, run.result, run.frame_data = frames[-1].index, result, frames[-1]
            passed = plan_for_frame(run, cfg, calib, robot, T_flange_tcp)
            t_end = time.perf_counter()
            # The process's own CPU time over the same span: what other processes on the machine do not inflate.
            cpu_ms = (time.process_time() - c0) * 1e3
        if not passed:
            raise RuntimeError(f"benchmark trajectory failed its checks: {run.message}")
        t = run.timings_ms
        after_ms = (t_end - t_frame) * 1e3
        stages["track"].append(result.timings_ms["total"])
        stages["trajectory"].append(t["plan_ms"])
        stages["reach_walk"].append(t["reach_walk_ms"])
        stages["collision"].append(t["collision_ms"])
        stages["checks"].append(t["checks_ms"])
        stages["moves"].append(t["moves_ms"])
        stages["robot+base"].append(after_ms - t["plan_ms"] - t["checks_ms"] - t["moves_ms"])
        stages["frame_to_first_command"].append(result.timings_ms["total"] + after_ms)
        stages["w/o track"].append(after_ms)
        stages["wall"].append((t_end - t0) * 1e3)
        stages["cpu"].append(cpu_ms)
    return {k: statistics.median(v) for k, v in stages.items()}


def bench_scenes() -> list[tuple[str, list[RGBDFrame], np.ndarray]]:
    """(name, frames, T_base_camera) of the scenes timed: two single rendered frames and the demo's
    press sequence (its last frame timed)."""
    scenes = []
    for w, h in ((640, 480), (1280, 720)):
        r = render(SceneSpec(width=w, height=h, groove="line", groove_angle_deg=15.0, groove_depth_m=0.01))
        scenes.append((f"{w}x{h}", [r.frame], r.truth.T_base_camera))
    demo = list(press_sequence(demo_spec(), DEMO_FRAMES, DEMO_ABSENT_FRAMES, DEMO_PRESS_FRAMES))
    scenes.append(("demo", [r.frame for r in demo], demo[-1].truth.T_base_camera))
    return scenes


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
    print("frame in memory -> first robot command (ms, median of", args.repeats, "runs, one thread for OpenCV), "
          "through deftrack.guide.plan_for_frame as deftrack-guide runs it")
    print(f"{'scene':<9} {'track':>7} {'robot+base':>10} {'traject.':>8} {'IK walk':>7} {'collis.':>7} "
          f"{'checks':>7} {'moves':>6} {'f->cmd':>7} {'w/o track':>9}")
    cpu_totals, wall_totals = [], []
    for name, frames, T_base_camera in bench_scenes():
        s = bench_scene(frames, T_base_camera, args.repeats)
        cpu_totals.append((name, s["cpu"]))
        wall_totals.append((name, s["wall"]))
        print(f"{name:<9} {s['track']:7.2f} {s['robot+base']:10.3f} {s['trajectory']:8.2f} {s['reach_walk']:7.2f} "
              f"{s['collision']:7.2f} {s['checks']:7.2f} {s['moves']:6.2f} {s['frame_to_first_command']:7.2f} "
              f"{s['w/o track']:9.2f}")
    print("(f->cmd: frame_to_first_command_ms as the run record computes it, the tracker's own total plus "
          "plan_for_frame; checks: plausibility, top face and the safety checks with the reach walk and the "
          "collision check in them; demo: the last frame of deftrack-guide demo's recording, rendered)")
    print("by the process's own CPU time, frame -> first robot command: "
          + ", ".join(f"{name} {ms:.2f} ms" for name, ms in cpu_totals))
    print("by the clock around the whole tracker call, frame -> first robot command: "
          + ", ".join(f"{name} {ms:.2f} ms" for name, ms in wall_totals))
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
