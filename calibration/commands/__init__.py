"""The work of each ``deftrack-calibrate`` subcommand, one module each, named in
:data:`calibration.cli.COMMAND_MODULES` and imported only when that subcommand runs: solving a sample set
needs numpy and OpenCV, not the robot's kinematics (Pinocchio, numba) or the camera and recording readers
(pyrealsense2, rosbags) that capture, the hover test and verify on one frame load. Each module's
``run(args)`` takes the parsed options with the config file applied (:func:`calibration.cli.apply_config`)
and returns the exit code."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable


def print_result(args: argparse.Namespace, result, print_text: Callable) -> None:
    """``result`` as one JSON object with ``--json``, else as ``print_text`` writes it for a person."""
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print_text(result)
