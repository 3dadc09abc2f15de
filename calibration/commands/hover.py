"""``deftrack-calibrate verify --hover``: the tool tip hovers above a board point where the calibration puts
it, every check of deftrack-guide first (a dry run without ``--execute``)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from calibration.calib_file import load_calibration
from calibration.commands import print_result
from calibration.config import load_motion_settings
from calibration.dataset import load_dataset
from calibration.hover import board_point_in_base, print_hover, run_hover
from deftrack.core.cli import EXIT_FAILED, EXIT_OK, parse_pose
from deftrack.core.runs import default_runs_dir, new_record_path, writable_runs_dir


def run(args: argparse.Namespace) -> int:
    safety, trajectory = load_motion_settings(args.config)
    robot_cfg = replace(args.robot_config, backend=args.robot, host=args.host, model=args.model)
    calib, dataset = load_calibration(args.calibration), load_dataset(args.dataset)
    flange = None if args.flange_pose is None else parse_pose(args.flange_pose)
    target = board_point_in_base(calib, dataset, corner=args.corner, sample=args.sample, image=args.image,
                                 T_base_flange_image=flange)
    record = args.record
    if record is None and args.execute:
        record = new_record_path(writable_runs_dir(default_runs_dir()), "hover")
    result = run_hover(calib, target, robot_cfg, safety, trajectory, args.height_m, execute=args.execute,
                       dwell_s=args.dwell_s, allow_untrusted=args.allow_untrusted, record_path=record)
    print_result(args, result, print_hover)
    if record is not None:
        print(f"run record: {record}", file=sys.stderr if args.json else sys.stdout)
    return EXIT_OK if result.ok else EXIT_FAILED
