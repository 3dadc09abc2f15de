"""Tracker speed per stage, on one core, next to the paper's plain loop and a frame copy.

Run::

    python -m deftrack.bench.tracker            # 640x480, 1280x720 and 1280x720 near, 200 repeats
    python -m deftrack.bench.tracker --repeats 50 --json
    python -m deftrack.bench.tracker --scenes 1280x720 "0.25 m"    # only the scenes whose label has these

For each scene it renders a noisy synthetic frame (a slanted groove in a sponge), then prints the
median and minimum milliseconds per frame of every tracker stage in ``surface`` and ``paper`` mode in
the steady state (one ``Tracker`` on frame after frame: the surface fit starts from the previous
frame's plane), the CPU time of a first frame (a new ``Tracker``: a cold fit), the paper's method
written as plain per-row Python loops (``paper_line_reference`` on the AOI), and one numpy copy of the
colour and depth frame (one pass over the frame, the memory-bandwidth floor), with the ratios of the
tracker's CPU time to that pass.
OpenCV runs single-threaded (``cv2.setNumThreads(1)``). Next to the wall-clock total it prints the
thread's CPU time per frame, which other processes on a busy machine disturb less, and the machine's
load average (1 min) before and after each scene: pin the process to one core and keep BLAS to one
thread for figures worth comparing (``taskset -c 0`` with ``OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1``).

The per-pixel work grows with the object's size in the image, so the scenes are the default camera
(0.6 m above the table) at both resolutions, plus the camera at 0.36 m and 0.3 m at 1280x720, where
the sponge's AOI is about 3x and 4.6x as large, and 0.25 m above the sponge's top (0.29 m above the
table, about 350x500 px of AOI); the header of each scene gives its AOI size. The budget is
``BUDGET_MS`` per 1280x720 frame on one core, which each scene's line compares the median against.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable

import cv2

from deftrack.core.frames import RGBDFrame
from deftrack.synthetic.scene import SceneSpec, render
from deftrack.tracker import kernels
from deftrack.tracker.config import DetectionConfig, TrackerConfig
from deftrack.tracker.detection import detect_object
from deftrack.tracker.paper import paper_line_reference
from deftrack.tracker.tracker import Tracker

#: (label, width, height, camera height in metres): the default camera, then a near one (a larger AOI).
SCENES = (("640x480", 640, 480, 0.6), ("1280x720", 1280, 720, 0.6),
          ("1280x720, near camera (0.36 m)", 1280, 720, 0.36),
          ("1280x720, near camera (0.3 m)", 1280, 720, 0.3),
          ("1280x720, camera 0.25 m above the object", 1280, 720, 0.29))
#: The tracker's budget per frame on one core, milliseconds.
BUDGET_MS = 3.0


def _median_min_ms(fn: Callable[[], object], repeats: int,
                   clock: Callable[[], float] = time.perf_counter) -> tuple[float, float]:
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append((clock() - t0) * 1e3)
    return statistics.median(times), min(times)


def _median_ms(fn: Callable[[], object], repeats: int, clock: Callable[[], float] = time.perf_counter) -> float:
    return _median_min_ms(fn, repeats, clock)[0]


def _first_frame_cpu_ms(frame: RGBDFrame, mode: str, repeats: int) -> list[float]:
    """CPU time (ms) of a new ``Tracker``'s first frame (no warm start), ``repeats`` times."""
    cpu_ms = []
    for _ in range(repeats):
        tracker = Tracker(DetectionConfig(), TrackerConfig(mode=mode))
        c0 = time.thread_time()
        tracker.track(frame)
        cpu_ms.append((time.thread_time() - c0) * 1e3)
    return cpu_ms


def _stage_medians(frame: RGBDFrame, mode: str, repeats: int) -> dict:
    """Steady state (the same ``Tracker`` on frame after frame, after five to warm up): the median ms of
    each stage and of the whole frame's CPU time, and under ``"min"`` their minima; under ``"first"`` the
    median and minimum CPU time of a first frame."""
    tracker = Tracker(DetectionConfig(), TrackerConfig(mode=mode))
    for _ in range(5):
        tracker.track(frame)
    per_stage: dict[str, list[float]] = {}
    cpu_ms = []
    for _ in range(repeats):
        c0 = time.thread_time()
        res = tracker.track(frame)
        cpu_ms.append((time.thread_time() - c0) * 1e3)
        for k, v in res.timings_ms.items():
            per_stage.setdefault(k, []).append(v)
    out: dict = {k: statistics.median(v) for k, v in per_stage.items()}
    out["cpu_total"] = statistics.median(cpu_ms)
    out["min"] = {k: min(v) for k, v in per_stage.items()} | {"cpu_total": min(cpu_ms)}
    first = _first_frame_cpu_ms(frame, mode, max(3, repeats // 4))
    out["first"] = {"cpu_total": statistics.median(first), "cpu_min": min(first)}
    if res.surface_model:
        out["surface_model"] = res.surface_model
    return out


def bench_resolution(width: int, height: int, repeats: int, camera_height_m: float = 0.6,
                     label: str | None = None) -> dict:
    """Median ms per stage of one scene (see the module docstring)."""
    frame = render(SceneSpec(width=width, height=height, camera_height_m=camera_height_m,
                             groove_angle_deg=20.0, seed=1)).frame
    det = detect_object(frame.color_rgb, frame.depth, DetectionConfig())
    if isinstance(det, str):
        raise SystemExit(f"benchmark scene {label or (width, height)}: {det}")
    out: dict = {"resolution": label or f"{width}x{height}", "camera_height_m": camera_height_m,
                 "aoi_px": list(det.bbox_px[2:]), "load_before": os.getloadavg()[0]}
    out["surface"] = _stage_medians(frame, "surface", repeats)
    out["paper"] = _stage_medians(frame, "paper", repeats)
    loops = max(3, repeats // 20)
    out["paper_loop_ms"] = _median_ms(lambda: paper_line_reference(det.depth, det.aoi_mask, 3), loops)
    copy = lambda: (frame.color_rgb.copy(), frame.depth.copy())  # noqa: E731
    out["frame_copy_ms"] = _median_ms(copy, repeats)
    out["frame_copy_cpu_ms"], out["frame_copy_cpu_min_ms"] = _median_min_ms(copy, repeats, time.thread_time)
    out["load_after"] = os.getloadavg()[0]
    return out


_NOT_STAGES = ("total", "cpu_total", "surface_model", "min", "first")


def _table(results: list[dict]) -> str:
    lines = []
    for r in results:
        s, p = r["surface"], r["paper"]
        aoi_w, aoi_h = r["aoi_px"]
        copy_cpu, copy_min = r["frame_copy_cpu_ms"], r["frame_copy_cpu_min_ms"]
        lines.append(f"== {r['resolution']}, AOI {aoi_w}x{aoi_h} px (ms per frame, 1 thread, median / minimum; "
                     f"load average {r['load_before']:.2f} before, {r['load_after']:.2f} after)")
        for mode, st in (("surface", s), ("paper", p)):
            stages = "  ".join(f"{k} {v:.3f}/{st['min'][k]:.3f}" for k, v in st.items() if k not in _NOT_STAGES)
            cpu, cpu_min = st["cpu_total"], st["min"]["cpu_total"]
            lines.append(f"  {mode:8s} steady state: total {st['total']:.3f}/{st['min']['total']:.3f} "
                         f"(CPU time {cpu:.3f}/{cpu_min:.3f}, {cpu / max(copy_cpu, 1e-9):.1f}x / "
                         f"{cpu_min / max(copy_min, 1e-9):.1f}x one numpy pass)   [{stages}]")
            cpu, cpu_min = st["first"]["cpu_total"], st["first"]["cpu_min"]
            lines.append(f"  {mode:8s} first frame: CPU time {cpu:.3f}/{cpu_min:.3f} "
                         f"({cpu / max(copy_cpu, 1e-9):.1f}x / {cpu_min / max(copy_min, 1e-9):.1f}x one numpy pass)")
        lines.append(f"  surface mode: the chosen top model {s.get('surface_model', '?')}, "
                     f"budget {BUDGET_MS:.1f} ms: {'within' if s['cpu_total'] <= BUDGET_MS else 'OVER'} "
                     "(steady-state CPU time, median)")
        lines.append(f"  paper method, plain Python loop   {r['paper_loop_ms']:.3f}")
        lines.append(f"  numpy copy of the frame (floor)   {r['frame_copy_ms']:.3f} "
                     f"(CPU time {copy_cpu:.3f}/{copy_min:.3f})")
        lines.append(f"  ratios: loop / paper mode {r['paper_loop_ms'] / p['total']:.1f}x   "
                     f"loop / surface mode {r['paper_loop_ms'] / s['total']:.1f}x   "
                     f"surface / frame copy {s['total'] / r['frame_copy_ms']:.1f}x   "
                     f"paper / frame copy {p['total'] / r['frame_copy_ms']:.1f}x")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=200, help="frames timed per measurement (median)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    ap.add_argument("--scenes", nargs="*", default=[], help="only the scenes whose label contains all of these")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    # The compiled kernels' one-off cost (from numba's on-disk cache, or a compile after a change), which
    # Tracker() pays before its first frame: reported apart from the per-frame figures.
    warm_up_s = kernels.warm_up()
    chosen = [sc for sc in SCENES if all(word in sc[0] for word in args.scenes)]
    if not chosen:
        raise SystemExit(f"--scenes {' '.join(args.scenes)}: no scene matches; the scenes are "
                         + "; ".join(sc[0] for sc in SCENES))
    results = [bench_resolution(w, h, args.repeats, cam_m, label) for label, w, h, cam_m in chosen]
    if args.json:
        print(json.dumps([r | {"kernels_warm_up_s": warm_up_s} for r in results], indent=1))
    else:
        print(f"compiled kernels (numba): loaded / compiled once in {warm_up_s:.2f} s before the first frame")
        print(_table(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
