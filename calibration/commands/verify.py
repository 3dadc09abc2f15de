"""``deftrack-calibrate verify`` on a sample set: PNGs of the predicted against the detected corners, and the
error table (exit 1: recalibrate)."""

from __future__ import annotations

import argparse

from calibration.calib_file import load_calibration
from calibration.commands import print_result
from calibration.dataset import load_dataset
from calibration.verify import print_verify_table, verify_calibration
from deftrack.core.cli import EXIT_FAILED, EXIT_OK


def run(args: argparse.Namespace) -> int:
    report = verify_calibration(load_calibration(args.calibration), load_dataset(args.dataset), args.out,
                                max_rms_px=args.max_px, max_rms_mm=args.max_mm)
    print_result(args, report, print_verify_table)
    return EXIT_FAILED if report.recalibrate else EXIT_OK
