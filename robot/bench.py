"""Benchmark: how much faster than real time the ``sim`` robot executes a cut, and what IK and the safety
checks cost.

    python -m robot.bench --repeats 5

Prints medians over the repeats: simulated seconds per wall second for the default 0.1 m cut on the
synthetic sponge (approach, plunge, cut, retreat), microseconds per FK / closed-form IK / step IK, and the
wall time of the safety checks.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from robot.config import RobotConfig, SafetyConfig, TrajectoryConfig
from robot.kinematics import URKinematics
from robot.safety import check_trajectory
from robot.sim import SimRobot
from robot.trajectory import Trajectory, build_trajectory


def default_cut(cfg: TrajectoryConfig | None = None, length_m: float = 0.1) -> Trajectory:
    """A straight cut along base y across the top (z 0.04 m) of the default sponge at base (0.45, 0)."""
    n = 41
    P = np.column_stack([np.full(n, 0.45), np.linspace(-length_m / 2, length_m / 2, n), np.full(n, 0.04)])
    return build_trajectory(P, np.tile([0.0, 0.0, 1.0], (n, 1)), cfg or TrajectoryConfig())


def bench_sim(repeats: int, model: str = "ur5e") -> dict:
    """The default cut on the ``sim`` robot: median simulated seconds, wall seconds, their ratio (and the
    same by the process's CPU time, which other processes on the machine do not inflate), steps."""
    traj = default_cut()
    ratios, walls, sims, steps, cpus = [], [], [], [], []
    for _ in range(repeats):
        with SimRobot(RobotConfig(model=model)) as robot:
            t0, c0 = time.perf_counter(), time.process_time()
            result = robot.move_path(traj.segments())
            wall = time.perf_counter() - t0
            cpus.append(time.process_time() - c0)
            if not result.ok:
                raise RuntimeError(f"benchmark cut failed: {result.reason}")
            steps.append(len(robot.trajectory.t_s))
        walls.append(wall)
        sims.append(result.duration_s)
        ratios.append(result.duration_s / wall)
    return {"sim_s": statistics.median(sims), "wall_s": statistics.median(walls),
            "realtime_ratio": statistics.median(ratios), "steps": int(statistics.median(steps)),
            "us_per_step": statistics.median(walls) / statistics.median(steps) * 1e6,
            # The process's own CPU time: what the ratio is on a machine with nothing else running.
            "cpu_realtime_ratio": statistics.median(sims) / max(statistics.median(cpus), 1e-9)}


def _time_us(fn, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def bench_kinematics(repeats: int, model: str = "ur5e") -> dict:
    kin = URKinematics(model, RobotConfig().T_flange_tcp)
    q = np.array(RobotConfig().sim_start_joints)
    T = kin.fk_tcp(q)
    T_near = T.copy()
    T_near[:3, 3] += 1e-4
    out = {"fk_us": [], "ik_all_us": [], "ik_near_us": []}
    for _ in range(repeats):
        out["fk_us"].append(_time_us(lambda: kin.fk_tcp(q), 2000))
        out["ik_all_us"].append(_time_us(lambda: kin.ik_all(T), 200))
        out["ik_near_us"].append(_time_us(lambda: kin.ik_near(T_near, q), 500))
    return {k: statistics.median(v) for k, v in out.items()}


def bench_safety(repeats: int, model: str = "ur5e") -> dict:
    traj = default_cut()
    kin = URKinematics(model, RobotConfig().T_flange_tcp)
    q = np.array(RobotConfig().sim_start_joints)
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        report = check_trajectory(traj, kin, SafetyConfig(), TrajectoryConfig(), q)
        walls.append(time.perf_counter() - t0)
        if not report.ok:
            raise RuntimeError(f"benchmark safety check failed:\n{report.to_text()}")
    return {"safety_ms": statistics.median(walls) * 1e3, "waypoints": len(traj.poses)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--model", default="ur5e")
    args = parser.parse_args(argv)
    sim = bench_sim(args.repeats, args.model)
    kin = bench_kinematics(args.repeats, args.model)
    safety = bench_safety(args.repeats, args.model)
    print(f"sim cut ({args.model}, {sim['steps']} steps at 500 Hz): {sim['sim_s']:.2f} s simulated in "
          f"{sim['wall_s']:.3f} s wall -> {sim['realtime_ratio']:.1f} x real time "
          f"({sim['us_per_step']:.0f} us per step), median of {args.repeats}; "
          f"{sim['cpu_realtime_ratio']:.1f} x real time by its own CPU time")
    print(f"fk_tcp {kin['fk_us']:.1f} us, ik_all (8 solutions) {kin['ik_all_us']:.0f} us, "
          f"ik_near (step) {kin['ik_near_us']:.0f} us")
    print(f"safety checks, {safety['waypoints']} waypoints: {safety['safety_ms']:.1f} ms")


if __name__ == "__main__":
    main()
