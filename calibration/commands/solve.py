"""``deftrack-calibrate solve``: solve a sample set, print the per-method table and write the calibration file."""

from __future__ import annotations

import argparse
import json
import logging

import numpy as np

from calibration.calib_file import check_output_path, save_calibration
from calibration.dataset import load_dataset
from calibration.solve import ALL_METHODS, SolveOptions, SolveReport, report_to_calibration, solve_dataset
from deftrack.core.cli import EXIT_FAILED, EXIT_OK

log = logging.getLogger("deftrack-calibrate")


def _fmt(v: float | None, spec: str = ".3f") -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, spec)


def print_solve_table(report: SolveReport) -> None:
    """The per-method table for people."""
    print(f"setup {report.setup}: {len(report.samples_used)} samples used, {len(report.samples_rejected)} rejected")
    for name, reason in report.samples_rejected:
        print(f"  rejected {name}: {reason}")
    print(f"{'method':<12}{'rot_deg':>9}{'trans_mm':>10}{'scatter_mm':>12}{'reproj_px':>11}{'loo_px':>9}"
          f"{'score':>8}")
    for name, m in report.methods.items():
        if m.error:
            print(f"{name:<12}  failed: {m.error}")
            continue
        mark = " *" if name == report.method else ""
        print(f"{name:<12}{_fmt(m.rotation_deg):>9}{_fmt(m.translation_mm):>10}{_fmt(m.scatter_mm):>12}"
              f"{_fmt(m.reprojection_rms_px):>11}{_fmt(m.loo_rms_px):>9}{_fmt(m.score):>8}{mark}")
        if m.excluded:
            print(f"{'':<12}  not chosen: {m.excluded}")
    if np.isfinite(report.best.loo_rms_px):
        print(f"chosen: {report.method} (lowest loo_px: predicts the corners of an image left out of the solve "
              f"{report.best.loo_rms_px:.2f} px RMS)")
    else:
        print(f"chosen: {report.method} (lowest score: corner residuals in units of the fitted noise; "
              "no leave-one-out was run)")
    refined = report.methods.get("refined")
    if refined is not None and refined.noise is not None:
        print(f"robot noise fitted: {refined.noise.robot_sigma_m * 1000.0:.3f} mm, "
              f"{refined.noise.robot_sigma_deg:.3f} deg per axis; corners {refined.noise.pixel_sigma_px:.2f} px")
        print(f"refined standard error: {_fmt(refined.std_translation_mm)} mm, "
              f"{_fmt(refined.std_rotation_deg, '.4f')} deg")
    for w in report.warnings:
        print(f"warning: {w}")
    print(f"{report.key}:")
    for row in report.X:
        print("  [" + ", ".join(f"{v: .6f}" for v in row) + "]")


def run(args: argparse.Namespace) -> int:
    check_output_path(args.out)
    methods = ALL_METHODS if not args.methods else tuple(m.strip() for m in args.methods.split(","))
    options = SolveOptions(methods=methods, robot_sigma_mm=args.robot_sigma_mm,
                           robot_sigma_deg=args.robot_sigma_deg, leave_one_out=not args.no_loo)
    dataset = load_dataset(args.dataset)
    report = solve_dataset(dataset, options)
    save_calibration(args.out, report_to_calibration(report, dataset))
    log.info("wrote %s", args.out)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print_solve_table(report)
        for reason in report.reasons:
            print(f"untrusted: {reason}")
        print(f"wrote {args.out}" + ("" if report.trusted else " (marked trusted: false)"))
    # Exit 1: the file is written, but marked untrusted; a script can tell from the code alone.
    return EXIT_OK if report.trusted else EXIT_FAILED
