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
import importlib
import sys
from dataclasses import fields, replace

from calibration.config import load_calibration_settings
from deftrack.core.cli import add_common_options, join_pose_values, parse_args, run_cli
from deftrack.core.errors import ConfigError
from robot.config import UR_MODELS

PROG = "deftrack-calibrate"

#: The module that does each subcommand's work (its ``run(args)``), imported only when that subcommand runs:
#: a solve, check or verify of a sample set then loads numpy, OpenCV and YAML but not the robot's kinematics
#: (Pinocchio, numba) nor the camera and recording readers, which cost a second of start-up. This table is
#: the one place the package imports by name (tests/test_layers.py checks its entries against the layers).
COMMAND_MODULES: dict[str, str] = {
    "capture": "calibration.commands.capture",
    "solve": "calibration.commands.solve",
    "check": "calibration.commands.check",
    "verify": "calibration.commands.verify",
    "verify one frame": "calibration.commands.verify_frame",
    "verify --hover": "calibration.commands.hover",
}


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


def command_of(args: argparse.Namespace) -> str:
    """The :data:`COMMAND_MODULES` entry the parsed options ask for (verify: on a sample set, on one frame of
    a recording or the camera, or the hover test); a verify without what it needs is a :class:`ConfigError`."""
    if args.command != "verify":
        return args.command
    if args.hover:
        return "verify --hover"
    if args.out is None:
        raise ConfigError("verify: --out FOLDER is required for the verify images (or pass --hover)")
    sources = [name for name, given in (("a sample set", args.dataset), ("--recording", args.recording),
                                        ("--camera", args.live_camera)) if given]
    if len(sources) != 1:
        raise ConfigError("verify: give one of a sample set folder, --recording FILE or --camera realsense"
                          + (f" (got {' and '.join(sources)})" if sources else ""))
    return "verify" if args.dataset else "verify one frame"


def run_command(args: argparse.Namespace) -> int:
    """The chosen subcommand's exit code, its module imported now (see :data:`COMMAND_MODULES`)."""
    args = apply_config(args)
    return importlib.import_module(COMMAND_MODULES[command_of(args)]).run(args)


def main(argv: list[str] | None = None) -> int:
    # Capture reports each sample as it goes, so INFO is shown by default.
    argv = join_pose_values(list(sys.argv[1:] if argv is None else argv))
    args = parse_args(_parser(), argv, default_verbosity=1)
    return run_cli(PROG, lambda: run_command(args))


if __name__ == "__main__":
    sys.exit(main())
