"""``deftrack-calibrate verify`` on one frame of a recording or of the live camera, at the flange pose given
or read from the robot (exit 1: recalibrate)."""

from __future__ import annotations

import argparse
from dataclasses import replace

from calibration.board import load_board
from calibration.calib_file import load_calibration
from calibration.commands import print_result
from calibration.frame_input import flange_pose_from_robot, live_frame, recording_frame
from calibration.verify import print_verify_table, verify_frame
from deftrack.core.cli import EXIT_FAILED, EXIT_OK, parse_pose
from deftrack.core.errors import ConfigError


def run(args: argparse.Namespace) -> int:
    calib = load_calibration(args.calibration)
    if args.flange_pose is not None:
        T_base_flange = parse_pose(args.flange_pose)
    elif args.robot_given:
        T_base_flange = None  # read once the frame is taken, as close to it as possible
    else:
        raise ConfigError("verify on one frame: give the flange pose it was taken at (--flange-pose "
                          "x,y,z,rx,ry,rz) or read it from the robot (--robot ur --host ADDRESS)")
    T_flange_tcp = None if args.frame_tcp_offset is None else parse_pose(args.frame_tcp_offset, "--tcp-offset")
    board = load_board(args.frame_board) if args.frame_board else None
    frame = recording_frame(args.recording, args.frame) if args.recording else live_frame()
    if T_base_flange is None:
        T_base_flange = flange_pose_from_robot(replace(args.robot_config, backend=args.robot, host=args.host,
                                                       model=args.model))
    report = verify_frame(calib, frame.gray, frame.intrinsics, T_base_flange, args.out, frame.name, board=board,
                          T_flange_tcp=T_flange_tcp, max_rms_px=args.max_px, max_rms_mm=args.max_mm)
    print_result(args, report, print_verify_table)
    return EXIT_FAILED if report.recalibrate else EXIT_OK
