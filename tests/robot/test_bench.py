"""The guidance and robot benchmarks run end to end and print every figure they promise (timings are
not asserted)."""

from __future__ import annotations

import re

import pytest

from deftrack.bench import guide as guide_bench
from robot import bench as robot_bench

pytestmark = pytest.mark.timeout(120)


def test_guide_benchmark_prints_latency_and_sim_speed(capsys) -> None:
    assert guide_bench.main(["--repeats", "1"]) == 0
    out = capsys.readouterr().out
    for size in ("640x480", "1280x720"):
        row = [line for line in out.splitlines() if line.startswith(size)]
        assert len(row) == 1 and len(re.findall(r"\d+\.\d+", row[0])) == 9, out
    assert re.search(r"largest joint difference [0-9.e+-]+ rad", out), out
    assert re.search(r"own CPU time, frame -> first robot command: 640x480 \d+\.\d+ ms, 1280x720 \d+\.\d+ ms", out), out
    assert re.search(r"kernels loaded in \d+ ms", out), out
    assert re.search(r"sim robot: \d+\.\d+ s of motion in \d+\.\d+ s wall = \d+\.\d+ x real time", out), out


def test_robot_benchmark_prints_sim_kinematics_and_checks(capsys) -> None:
    robot_bench.main(["--repeats", "1"])
    out = capsys.readouterr().out
    assert re.search(r"-> \d+\.\d+ x real time", out), out
    assert re.search(r"fk_tcp \d+\.\d+ us, ik_all \(8 solutions\) \d+ us", out), out
    assert re.search(r"safety checks, \d+ waypoints: \d+\.\d+ ms", out), out
