"""``deftrack-calibrate check``: check a calibration against a fresh sample set (exit 1: recalibrate)."""

from __future__ import annotations

import argparse
import json

from calibration.calib_file import load_calibration
from calibration.check import check_calibration
from calibration.dataset import load_dataset
from deftrack.core.cli import EXIT_FAILED, EXIT_OK


def run(args: argparse.Namespace) -> int:
    report = check_calibration(load_calibration(args.calibration), load_dataset(args.dataset),
                               max_scatter_mm=args.max_scatter_mm, max_moved_mm=args.max_moved_mm,
                               max_moved_deg=args.max_moved_deg)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print(f"{report.samples_used} samples: board scatter {report.scatter_mm:.2f} mm, "
              f"reprojection {report.reprojection_rms_px:.2f} px"
              + (f", fresh solve differs by {report.moved_mm:.2f} mm / {report.moved_deg:.3f} deg"
                 if report.moved_mm is not None else ""))
        print("recalibrate: " + ("; ".join(report.reasons) if report.recalibrate else "no, the calibration holds"))
    # A script can tell from the exit code alone whether the camera must be recalibrated.
    return EXIT_FAILED if report.recalibrate else EXIT_OK
