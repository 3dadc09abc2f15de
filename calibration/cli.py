"""``deftrack-calibrate``: hand-eye calibration of the camera against the robot (capture, solve, check).

Calibrate the simulated cell end to end::

    deftrack-calibrate capture --robot sim --camera sim --out handeye_set
    deftrack-calibrate solve handeye_set --out calibration.yaml

Check an existing calibration against a fresh sample set (after the camera may have been bumped)::

    deftrack-calibrate capture --robot ur --host 192.168.1.10 --camera realsense --out fresh_set
    deftrack-calibrate check --calibration calibration.yaml fresh_set

See it in the images (PNGs with the predicted and detected corners, base and TCP axes)::

    deftrack-calibrate verify --calibration calibration.yaml fresh_set --out verify_pngs

or in one frame of a recording, or of the live camera, at the flange pose given or read from the robot::

    deftrack-calibrate verify --calibration calibration.yaml --recording rec.db3 --frame 12 \
        --flange-pose 0.4,0.1,0.5,3.14,0,0 --out verify_pngs
    deftrack-calibrate verify --calibration calibration.yaml --camera realsense --robot ur --host 192.168.1.10 \
        --out verify_pngs

See it at the cell: the tool tip hovers 50 mm above the board centre where the calibration puts it (every
check of deftrack-guide first; a dry run that moves nothing without --execute)::

    deftrack-calibrate verify --hover --robot ur --host 192.168.1.10 --calibration calibration.yaml fresh_set --execute
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import fields, replace

import numpy as np

from calibration.board import load_board
from calibration.calib_file import HandEyeCalibration, check_output_path, load_calibration, save_calibration
from calibration.capture import capture_from_cli
from calibration.check import check_calibration
from calibration.config import load_calibration_settings, load_motion_settings
from calibration.dataset import load_dataset
from calibration.frame_input import flange_pose_from_robot, live_frame, recording_frame
from calibration.hover import board_point_in_base, print_hover, run_hover
from calibration.solve import ALL_METHODS, SolveOptions, report_to_calibration, solve_dataset
from calibration.verify import VerifyReport, print_verify_table, verify_calibration, verify_frame
from deftrack.core.cli import (
    EXIT_FAILED,
    EXIT_OK,
    add_common_options,
    join_pose_values,
    parse_args,
    parse_pose,
    run_cli,
)
from deftrack.core.errors import ConfigError
from deftrack.core.runs import default_runs_dir, new_record_path, writable_runs_dir
from robot.config import UR_MODELS

PROG = "deftrack-calibrate"


def _parser() -> argparse.ArgumentParser:
    # Options left out take their value from --config (the robot and calibration sections), or from the
    # built-in defaults shown in configs/default.yaml; so the defaults here are None.
    p = argparse.ArgumentParser(prog=PROG, description="Hand-eye calibration: capture, solve, check.")
    add_common_options(p)
    config = argparse.ArgumentParser(add_help=False)
    config.add_argument("--config", help="config file (YAML): robot and calibration sections (verify --hover: "
                                          "also safety and trajectory); default: built-in")
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("capture", parents=[config],
                       help="move the robot through poses and record board images with the poses")
    c.add_argument("--robot", choices=("sim", "ur"), help="robot backend (overrides robot.backend)")
    c.add_argument("--host", help="robot controller address for ur (overrides robot.host)")
    c.add_argument("--camera", choices=("realsense", "sim"), help="overrides calibration.camera")
    c.add_argument("--out", required=True, help="dataset folder to write")
    c.add_argument("--poses", help="'auto', 'manual', or a YAML file of UR pose vectors (calibration.poses)")
    c.add_argument("--setup", choices=("eye_to_hand", "eye_in_hand"), help="overrides calibration.setup")
    c.add_argument("--count", type=int, help="number of auto poses (calibration.count)")
    c.add_argument("--rotation-deg", type=float, help="auto: rotation about each axis (calibration.rotation_deg)")
    c.add_argument("--translation-m", type=float,
                   help="auto: translation along each axis (calibration.translation_m)")
    c.add_argument("--speed-mps", type=float, help="linear speed of the moves (calibration.speed_mps)")
    c.add_argument("--frames", type=int, help="frames averaged per sample (calibration.frames)")
    c.add_argument("--settle-s", type=float, help="wait after each move before grabbing (calibration.settle_s)")
    c.add_argument("--pivot-m", type=float,
                   help="auto: rotate about this point on the tool z axis (default 0 eye-to-hand, 0.4 eye-in-hand)")
    c.add_argument("--tcp-offset", type=float, nargs=6, default=None, metavar=("X", "Y", "Z", "RX", "RY", "RZ"),
                   help="TCP to make active, in the flange frame (UR pose vector; default the flange, or the "
                        "board centre with the sim camera eye-to-hand)")
    c.add_argument("--board", help="board.yaml (calibration.board; default: the 10x7 ChArUco board)")
    c.add_argument("--model", choices=UR_MODELS, help="UR model for the reach checks (overrides robot.model)")
    c.add_argument("--seed", type=int, help="sim camera noise seed (calibration.seed)")

    s = sub.add_parser("solve", parents=[config], help="solve a dataset and write the calibration file")
    s.add_argument("dataset", help="dataset folder (board.yaml, camera.yaml, samples.yaml, images)")
    s.add_argument("--out", required=True, help="calibration file to write")
    s.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    s.add_argument("--methods", default=None, help="comma-separated subset of the methods")
    s.add_argument("--robot-sigma-mm", type=float,
                   help="robot pose noise per axis (mm); a floor, raised where the data show more")
    s.add_argument("--robot-sigma-deg", type=float,
                   help="robot rotation noise per axis (deg); a floor, raised where the data show more")
    s.add_argument("--no-loo", action="store_true", help="skip the leave-one-out validation")

    k = sub.add_parser("check", parents=[config], help="verify a calibration against a fresh dataset")
    k.add_argument("dataset", help="fresh dataset folder")
    k.add_argument("--calibration", required=True, help="calibration file to check")
    k.add_argument("--json", action="store_true")
    k.add_argument("--max-scatter-mm", type=float, help="calibration.max_scatter_mm")
    k.add_argument("--max-moved-mm", type=float, help="calibration.max_moved_mm")
    k.add_argument("--max-moved-deg", type=float, help="calibration.max_moved_deg")

    v = sub.add_parser("verify", parents=[config],
                       help="draw a calibration over a sample set's images, or one frame (PNGs), and report its "
                            "error")
    v.add_argument("dataset", nargs="?", help="sample set folder (or --recording / --camera for one frame)")
    v.add_argument("--calibration", required=True, help="calibration file to verify")
    v.add_argument("--out", help="folder for the PNGs (required without --hover)")
    v.add_argument("--json", action="store_true")
    v.add_argument("--max-px", type=float, default=2.0, help="RMS corner error (px) that calls for recalibration")
    v.add_argument("--max-mm", type=float, default=2.0, help="RMS board error (mm) that calls for recalibration")
    f = v.add_argument_group("one frame instead of a sample set: the board's pose is the calibration's own")
    f.add_argument("--recording", help="a recording (RealSense .bag/.db3 or a ROS bag): verify on one of its frames")
    f.add_argument("--frame", type=int, default=0, metavar="N", help="--recording: the frame number (from 0)")
    f.add_argument("--camera", dest="live_camera", choices=("realsense",),
                   help="verify on a frame of the live camera")
    f.add_argument("--tcp-offset", dest="frame_tcp_offset", nargs="+", default=None, metavar="V",
                   help="where the TCP axes are drawn: the TCP in the flange frame, x,y,z,rx,ry,rz "
                        "(default: at the flange)")
    f.add_argument("--board", dest="frame_board", metavar="FILE",
                   help="board.yaml (default: the board the calibration was solved with)")
    h = v.add_argument_group("hover test (--hover): the TCP hovers above a board point the camera sees")
    h.add_argument("--hover", action="store_true",
                   help="move the TCP to --height-m above the board point where the calibration puts it (dry run "
                        "without --execute); every check of deftrack-guide runs first")
    h.add_argument("--robot", choices=("sim", "ur"), help="robot backend (overrides robot.backend); on one frame "
                                                           "without --flange-pose the pose is read from it")
    h.add_argument("--host", help="robot controller address for ur (overrides robot.host)")
    h.add_argument("--model", choices=UR_MODELS, help="UR model (overrides robot.model)")
    h.add_argument("--execute", action="store_true", help="move the arm (default: print the poses and checks only)")
    h.add_argument("--height-m", type=float, default=0.05, help="tool tip height above the board point (m)")
    h.add_argument("--corner", type=int, default=None, metavar="I",
                   help="hover above board corner id I instead of the board centre")
    h.add_argument("--sample", help="eye_in_hand: the sample image whose board pose is used (default: the first)")
    h.add_argument("--image", help="an image of the board lying in the cell (needed eye_to_hand: the samples show "
                                   "the board on the tool)")
    h.add_argument("--flange-pose", nargs="+", default=None, metavar="V",
                   help="the flange pose the frame (or, eye_in_hand, the --hover --image) was taken at: UR pose "
                        "vector x,y,z,rx,ry,rz, base frame (a frame without it: read from --robot)")
    h.add_argument("--dwell-s", type=float, default=5.0, help="how long the TCP stays at the hover point (s)")
    h.add_argument("--record", help="write the run's record (JSON) here; with --execute it is written by "
                   "default to the user's runs folder ($XDG_DATA_HOME/deftrack/runs/hover_*.json)")
    h.add_argument("--allow-untrusted", action="store_true",
                   help="use a calibration its solve marked untrusted (as deftrack-guide --allow-untrusted)")
    return p


def apply_config(args: argparse.Namespace) -> argparse.Namespace:
    """Fill every option left out on the command line from the config file (or the built-in defaults).

    The calibration settings are rebuilt from the merged values, so an option is checked like the file.
    """
    robot, settings = load_calibration_settings(args.config)
    args.robot_config = robot
    # Whether the robot backend was named, before the config fills it in (verify on one frame reads the
    # flange pose from a robot only when asked to).
    args.robot_given = getattr(args, "robot", None) is not None
    for key, value in (("robot", robot.backend), ("host", robot.host), ("model", robot.model)):
        if getattr(args, key, "absent") is None:
            setattr(args, key, value)
    given = {f.name: getattr(args, f.name) for f in fields(settings)
             if getattr(args, f.name, None) is not None}
    try:
        settings = replace(settings, **given)
    except ValueError as exc:
        msg = str(exc)
        name = msg.split()[0].rstrip(":")
        raise ConfigError(f"--{name.replace('_', '-')}{msg[len(name):]}") from None
    for f in fields(settings):
        if hasattr(args, f.name) and getattr(args, f.name) is None:
            setattr(args, f.name, getattr(settings, f.name))
    args.settings = settings
    return args


def _fmt(v: float | None, spec: str = ".3f") -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, spec)


def print_solve_table(report: object) -> None:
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


def run_solve(args: argparse.Namespace) -> int:
    check_output_path(args.out)
    methods = ALL_METHODS if not args.methods else tuple(m.strip() for m in args.methods.split(","))
    options = SolveOptions(methods=methods, robot_sigma_mm=args.robot_sigma_mm,
                           robot_sigma_deg=args.robot_sigma_deg, leave_one_out=not args.no_loo)
    dataset = load_dataset(args.dataset)
    report = solve_dataset(dataset, options)
    save_calibration(args.out, report_to_calibration(report, dataset))
    logging.getLogger(PROG).info("wrote %s", args.out)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        print_solve_table(report)
        for reason in report.reasons:
            print(f"untrusted: {reason}")
        print(f"wrote {args.out}" + ("" if report.trusted else " (marked trusted: false)"))
    # Exit 1: the file is written, but marked untrusted; a script can tell from the code alone.
    return EXIT_OK if report.trusted else EXIT_FAILED


def run_check(args: argparse.Namespace) -> int:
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


def run_hover_test(args: argparse.Namespace) -> int:
    safety, trajectory = load_motion_settings(args.config)
    robot_cfg = replace(args.robot_config, backend=args.robot, host=args.host, model=args.model)
    calib, dataset = load_calibration(args.calibration), load_dataset(args.dataset)
    flange = None if args.flange_pose is None else parse_pose(args.flange_pose)
    target = board_point_in_base(calib, dataset, corner=args.corner, sample=args.sample, image=args.image,
                                 T_base_flange_image=flange)
    record = args.record
    if record is None and args.execute:
        record = new_record_path(writable_runs_dir(default_runs_dir()), "hover")
    run = run_hover(calib, target, robot_cfg, safety, trajectory, args.height_m, execute=args.execute,
                    dwell_s=args.dwell_s, allow_untrusted=args.allow_untrusted, record_path=record)
    _report(args, run, print_hover)
    if record is not None:
        print(f"run record: {record}", file=sys.stderr if args.json else sys.stdout)
    return EXIT_OK if run.ok else EXIT_FAILED


def run_verify(args: argparse.Namespace) -> int:
    if args.hover:
        return run_hover_test(args)
    if args.out is None:
        raise ConfigError("verify: --out FOLDER is required for the verify images (or pass --hover)")
    calib = load_calibration(args.calibration)
    sources = [name for name, given in (("a sample set", args.dataset), ("--recording", args.recording),
                                        ("--camera", args.live_camera)) if given]
    if len(sources) != 1:
        raise ConfigError("verify: give one of a sample set folder, --recording FILE or --camera realsense"
                          + (f" (got {' and '.join(sources)})" if sources else ""))
    if args.dataset:
        report = verify_calibration(calib, load_dataset(args.dataset), args.out,
                                    max_rms_px=args.max_px, max_rms_mm=args.max_mm)
    else:
        report = _verify_one_frame(args, calib)
    _report(args, report, print_verify_table)
    return EXIT_FAILED if report.recalibrate else EXIT_OK


def _verify_one_frame(args: argparse.Namespace, calib: HandEyeCalibration) -> VerifyReport:
    """``verify`` on frame --frame of --recording or on the live camera, at --flange-pose or the robot's."""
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
    return verify_frame(calib, frame.gray, frame.intrinsics, T_base_flange, args.out, frame.name, board=board,
                        T_flange_tcp=T_flange_tcp, max_rms_px=args.max_px, max_rms_mm=args.max_mm)


def _report(args: argparse.Namespace, result, print_text) -> None:
    """``result`` as one JSON object with ``--json``, else as ``print_text`` writes it for a person."""
    if args.json:
        print(json.dumps(result.to_dict()))
    else:
        print_text(result)


def run_capture(args: argparse.Namespace) -> int:
    opts = args.settings.capture_options(args.model)
    result = capture_from_cli(args.robot, args.host, args.camera, args.out, opts, args.board or None,
                              args.tcp_offset)
    print(f"captured {result.stored} samples into {args.out} ({result.dropped} views dropped, "
          f"{result.skipped} poses skipped as unreachable)")
    return 0


def main(argv: list[str] | None = None) -> int:
    # Capture reports each sample as it goes, so INFO is shown by default.
    argv = join_pose_values(list(sys.argv[1:] if argv is None else argv))
    args = parse_args(_parser(), argv, default_verbosity=1)
    commands = {"solve": run_solve, "check": run_check, "capture": run_capture, "verify": run_verify}
    return run_cli(PROG, lambda: commands[args.command](apply_config(args)))
