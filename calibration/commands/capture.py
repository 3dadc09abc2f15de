"""``deftrack-calibrate capture``: move the robot through views of the board and record a sample set."""

from __future__ import annotations

import argparse

from calibration.capture import capture_from_cli
from deftrack.core.cli import EXIT_OK


def run(args: argparse.Namespace) -> int:
    opts = args.settings.capture_options(args.model)
    result = capture_from_cli(args.robot, args.host, args.camera, args.out, opts, args.board or None,
                              args.tcp_offset)
    print(f"captured {result.stored} samples into {args.out} ({result.dropped} views dropped, "
          f"{result.skipped} poses skipped as unreachable)")
    return EXIT_OK
