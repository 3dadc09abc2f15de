"""Checks a person makes at a glance, run before the physics (reach, joints, collisions).

A plan that cuts upwards, a surface in mid-air or under the table, an approach from below, a camera
under the table: each is the sign of a wrong calibration (inverted, in millimetres, for another cell)
or a wrong frame, not of a hard motion problem, and each is named as such. They are cheap and run first,
so an absurd plan is refused at once instead of after seconds of IK along a move of hundreds of metres.
"""

from __future__ import annotations

import numpy as np

from robot.config import SafetyConfig
from robot.safety import Check, _check, _wp
from robot.trajectory import Trajectory


def tool_tilt_deg(T_base_tcp: np.ndarray) -> float:
    """Angle (deg) between the tool's z axis (the direction it points) and straight down, base -z."""
    return float(tool_tilts_deg(np.asarray(T_base_tcp, dtype=float)[None])[0])


def tool_tilts_deg(T_base_tcp: np.ndarray) -> np.ndarray:
    """(K,) :func:`tool_tilt_deg` of each of the poses (K, 4, 4) at once."""
    Z = np.asarray(T_base_tcp, dtype=float).reshape(-1, 4, 4)[:, :3, 2]
    norm = np.sqrt(np.einsum("ij,ij->i", Z, Z))
    return np.degrees(np.arccos(np.clip(-Z[:, 2] / np.maximum(norm, 1e-12), -1.0, 1.0)))


def check_plausibility(traj: Trajectory, safety: SafetyConfig, T_base_camera: np.ndarray | None = None) -> list[Check]:
    """The at-a-glance checks of ``traj`` (base frame, metres), one :class:`Check` each, in a fixed order.

    tool_direction   : every pose's tool z within ``max_tool_tilt_deg`` of base -z (it points into the
                       object from above).
    approach_above   : approach and retreat at least ``min_approach_clearance_m`` above the path's highest point.
    surface_height   : every path point between ``surface_height_min_m`` and ``surface_height_max_m``
                       above ``table_z_m``.
    camera_pose      : (with ``T_base_camera``, (4, 4) camera -> base) the camera at least
                       ``min_camera_height_m`` above the table, and the surface facing it (the outward
                       normals point towards the camera).
    """
    names = traj.names
    checks: list[Check] = []

    problems = []
    mats = traj.matrix_array()
    tilts = tool_tilts_deg(mats)
    finite = tilts[np.isfinite(tilts)]
    worst = max(0.0, float(finite.max())) if len(finite) else 0.0
    for i in np.flatnonzero(~(tilts <= safety.max_tool_tilt_deg)).tolist():
        tilt, T = float(tilts[i]), mats[i]
        way = "upwards" if T[2, 2] > 0 else "sideways"
        problems.append(f"{_wp(i, names)}: the tool points {way}, {tilt:.0f} deg from straight down "
                        f"(max_tool_tilt_deg {safety.max_tool_tilt_deg:.0f})")
    checks.append(_check("tool_direction", problems,
                         f"tool within {worst:.1f} deg of straight down <= {safety.max_tool_tilt_deg:.0f} deg"))

    P_path = np.asarray(traj.path_surface_m, dtype=float).reshape(-1, 3)
    top_z = float(np.max(P_path[:, 2])) if len(P_path) else float("nan")
    problems = []
    for i, (name, T) in enumerate(traj.poses):
        if name in ("approach", "retreat"):
            above = float(T[2, 3]) - top_z
            if not above >= safety.min_approach_clearance_m:
                need_mm = safety.min_approach_clearance_m * 1000
                problems.append(f"{_wp(i, names)}: {above * 1000:.1f} mm above the path's highest point "
                                f"(needs {need_mm:.1f} mm; it would approach from below)")
    checks.append(_check("approach_above", problems, "approach and retreat above the path"))

    h = P_path[:, 2] - safety.table_z_m
    lo, hi = safety.surface_height_min_m, safety.surface_height_max_m
    bad = ~((h >= lo) & (h <= hi))
    problems = []
    if np.any(bad):
        k = int(np.flatnonzero(bad)[np.argmax(np.abs(np.nan_to_num(h[bad], nan=np.inf)))])
        where = "under the table" if h[k] < lo else "in the air"
        problems.append(f"path point {k}: the object's surface is {h[k] * 1000:.0f} mm above the table, {where} "
                        f"(expected {lo * 1000:.0f}..{hi * 1000:.0f} mm; is the calibration inverted or not in "
                        f"metres?); {int(bad.sum())} of {len(h)} path points outside")
    checks.append(_check("surface_height", problems,
                         f"surface {np.min(h) * 1000:.0f}..{np.max(h) * 1000:.0f} mm above the table"
                         if len(h) else "no path"))

    if T_base_camera is not None:
        T = np.asarray(T_base_camera, dtype=float)
        cam = T[:3, 3]
        problems = []
        height = float(cam[2] - safety.table_z_m)
        if not height >= safety.min_camera_height_m:
            problems.append(f"the camera is {height * 1000:.0f} mm above the table (at least "
                            f"{safety.min_camera_height_m * 1000:.0f} mm expected: is the calibration inverted?)")
        N = np.asarray(traj.normals_base, dtype=float).reshape(-1, 3)
        if len(N) and len(P_path) == len(N):
            facing = np.einsum("ij,ij->i", N, cam[None, :] - P_path)
            away = ~(facing > 0)
            if np.any(away):
                k = int(np.flatnonzero(away)[0])
                problems.append(f"path point {k}: the surface faces away from the camera ({int(away.sum())} of "
                                f"{len(N)} points): the camera cannot have seen it from there")
        checks.append(_check("camera_pose", problems, f"camera {height:.2f} m above the table, facing the surface"))
    return checks
