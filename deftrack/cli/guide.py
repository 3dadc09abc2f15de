"""``deftrack-guide``: turn the deformation into a checked cut/mark trajectory and (with ``--execute``)
run it on the simulated robot or a UR arm.

    deftrack-guide demo                                   # dry run on the bundled demo
    deftrack-guide sponge.db3 --calibration cell.yaml --robot sim --execute
    deftrack-guide realsense --calibration cell.yaml --robot ur --host 192.168.1.10 --execute
    deftrack-guide show runs/20261216T103000_123456Z_4242.json

Without ``--execute`` nothing moves: the target poses and the check results are printed. Every run
writes a run record with a preview PNG (the plan drawn on the camera image) and a profile PNG next to it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from deftrack.config import load_config
from deftrack.core.cli import (
    EXIT_CODES_HELP,
    EXIT_FAILED,
    EXIT_OK,
    add_common_options,
    join_pose_values,
    parse_args,
    parse_pose,
    run_cli,
)
from deftrack.core.demo_data import DEMO_CALIBRATION
from deftrack.core.errors import DeftrackError
from deftrack.core.transforms import pose_vector_to_matrix
from deftrack.guide import GuideHooks, backend_words, run_guide, tool_direction_words
from deftrack.output.preview import draw_preview
from deftrack.output.replay import Replay
from deftrack.output.run_files import preview_from_record
from deftrack.output.writers import write_png_atomic

PROG = "deftrack-guide"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG, description="Guide the robot along the deformation (a dry run unless --execute). "
        f"'{PROG} show RUN_RECORD' prints an earlier run and draws its preview again.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", help="a recording (.bag, .db3, .mcap, ROS 2 bag folder), 'realsense[:SERIAL]' or 'demo'")
    p.add_argument("--calibration", help="hand-eye calibration file (YAML) from deftrack-calibrate; "
                   "'demo' runs use the bundled one")
    p.add_argument("--config", help="config file (YAML); default: built-in defaults")
    p.add_argument("--task", choices=["cut", "mark"], help="cut into the object or mark its surface "
                   "(overrides trajectory.task)")
    p.add_argument("--robot", choices=["sim", "ur"], help="robot backend: sim = simulated robot, ur = a UR "
                   "controller over RTDE (overrides robot.backend)")
    p.add_argument("--host", help="robot controller address for --robot ur (overrides robot.host)")
    p.add_argument("--frame", default="last", help="frame index to use, or 'last' (default)")
    p.add_argument("--execute", action="store_true", help="move the robot (default: dry run, nothing moves); "
                   "on a terminal it asks for confirmation first")
    p.add_argument("--yes", action="store_true", help="with --execute: move without asking (for automation; "
                   "the run record notes it); needed when there is no terminal")
    p.add_argument("--allow-untrusted", action="store_true",
                   help="use a calibration that deftrack-calibrate solve marked untrusted (the run record says so)")
    p.add_argument("--json", action="store_true", help="one JSON object on standard output")
    p.add_argument("--runs-dir", help="folder for run records, relative to the current folder "
                   "(overrides guide.runs_dir)")
    p.add_argument("--capture-flange-pose", metavar="X,Y,Z,RX,RY,RZ",
                   help="eye-in-hand on a recording (required there): the flange pose when the frame was "
                        "taken, UR pose vector in the base frame (m, rad); a live camera uses the pose now")
    p.add_argument("--reader", choices=["auto", "rosbags", "realsense"], default="auto",
                   help="how to read a .bag/.db3 file (default: by its layout)")
    p.add_argument("--rerun", metavar="FILE.rrd", help="write a 3D replay of the run (rerun format; "
                   "needs pip install 'deftrack[viz]')")
    p.add_argument("--rerun-spawn", action="store_true", help="also open the rerun viewer on the replay")
    return add_common_options(p)


def build_show_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"{PROG} show", description="Print an earlier run's summary and draw its "
                                "preview again from the run record.", epilog=EXIT_CODES_HELP,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("record", help="a run record (.json) written by deftrack-guide")
    p.add_argument("--out", help="where to write the re-drawn preview PNG (default: "
                   "<record>_preview_again.png next to the record)")
    return add_common_options(p)


def plan_table(doc: dict) -> list[str]:
    """The plan in words an operator reads: where the tool tip goes and which way the tool points."""
    lines = [f"source {doc['source']}, frame {doc['frame']} (t = {doc['stamp_s']:.3f} s), task {doc['task']}"]
    if doc.get("calibration_quality"):
        lines.append(doc["calibration_quality"])
    for reason in doc.get("untrusted_reasons_overridden") or []:
        lines.append(f"UNTRUSTED calibration used (--allow-untrusted): {reason}")
    r = doc.get("tracker_result") or {}
    if r.get("found"):
        lines.append(f"deformation: {r['shape']}, {len(r['line_px'])} points, "
                     f"{r['max_deformation_m'] * 1000:.1f} mm deep, confidence {r['confidence']:.2f}")
    if doc["poses"]:
        lines.append("target poses: tool tip x y z in the robot base frame, mm; tool direction")
        lines.append(f"  {'#':>3} {'name':<9}{'x':>9}{'y':>9}{'z':>9}  tool direction")
        for i, item in enumerate(doc["poses"]):
            T = pose_vector_to_matrix(item["pose"])
            x, y, z = T[:3, 3] * 1000
            lines.append(f"  {i:>3} {item['name']:<9}{x:9.1f}{y:9.1f}{z:9.1f}  {tool_direction_words(T)}")
    if doc.get("moves"):
        sent = "sent to the robot" if doc.get("executed") else "what --execute sends"
        lines.append(f"moves ({sent}), each checked along its whole length; its minimum clearance to the cell "
                     "and between the arm's own parts:")
        for i, m in enumerate(doc["moves"]):
            lines.append(f"  {i:>3} {m['name']:<9}{m['kind']:<7}{move_target_words(m):<44}{clearance_words(m)}")
    if doc["checks"]:
        lines.append("checks (at a glance first, then reach and joints):")
        for c in doc["checks"]:
            mark = "skip" if c.get("not_run") else ("ok" if c["ok"] else "FAIL")
            lines.append(f"  [{mark:>4}] {c['name']:<18} {c['detail']}")
    return lines


def move_target_words(move: dict) -> str:
    """Where a move goes: ``to joints (deg) [..]`` for a joint move, ``through 21 poses to x y z mm`` for a
    linear one (the tool tip, base frame)."""
    last = move["targets"][-1]
    x, y, z = np.asarray(last["pose"][:3]) * 1000
    if move["kind"] == "joint":
        deg = " ".join(f"{v:.0f}" for v in np.degrees(last["joints_rad"]))
        return f"joints [{deg}] deg"
    n = len(move["targets"])
    return f"{'to' if n == 1 else f'through {n} poses to'} {x:.1f} {y:.1f} {z:.1f} mm"


def clearance_words(move: dict) -> str:
    """``cell 43 mm (wrist_1_link within 43 mm of obstacle "camera"); own 33 mm (base_link within 33 mm of
    link "upper_arm_link")``: the closest approach to the cell and between the arm's own parts, or that it
    was not measured."""
    words = []
    for key, name in (("cell", "cell"), ("self", "own")):
        c = move.get(f"{key}_clearance_m")
        if c is not None:
            words.append(f"{name} {c * 1000:.0f} mm ({move.get(f'{key}_closest', '')})")
    if not words and move.get("clearance_m") is not None:
        words.append(f"{move['clearance_m'] * 1000:.0f} mm ({move.get('closest', '')})")
    return "; ".join(words) or "clearance not measured"


def outcome_lines(doc: dict) -> list[str]:
    robot = doc.get("robot") or {}
    lines = [doc["message"]]
    if robot.get("driven"):
        moved = "driven" if doc["executed"] else "connected, not moved"
        lines.append(f"robot: {robot['driven']} ({robot.get('model', '')}, {moved})")
    for key, label in (("preview", "preview (the plan on the camera image)"), ("profile", "profile along the path")):
        if doc.get("files", {}).get(key):
            lines.append(f"{label}: {doc['files'][key]}")
    if doc.get("record_path"):
        lines.append(f"run record: {doc['record_path']}")
    return lines


def format_table(run) -> str:
    """The table a person reads: the plan, the checks, then the outcome and the files written."""
    doc = {**run.to_dict(), "record_path": run.record_path,
           "tracker_result": None if run.result is None else run.result.to_dict()}
    return "\n".join(plan_table(doc) + outcome_lines(doc))


def ask_to_move(run, stream_in=sys.stdin, stream_out=sys.stderr) -> bool:
    """Show the plan and its preview's path and ask the operator; only 'y' or 'yes' goes."""
    stream_out.write(f"about to move the {backend_words(run.backend, run.host)}: look at the preview first: "
                     f"{run.files.get('preview', '(not written)')}\nmove the arm now? [y/N] ")
    stream_out.flush()
    answer = stream_in.readline()
    return answer.strip().lower() in ("y", "yes")


def terminal_progress(stream=sys.stderr):
    """``progress(k, n)`` writing 'waypoint k of n' on one line of a terminal."""

    def show(k: int, n: int) -> None:
        stream.write(f"\rmoving: waypoint {k} of {n}")
        if k >= n:
            stream.write("\n")
        stream.flush()

    return show


def show_main(argv: list[str]) -> int:
    args = parse_args(build_show_parser(), argv)

    def body() -> int:
        path = Path(args.record)
        try:
            record = json.loads(path.read_text())
        except OSError as exc:
            raise DeftrackError(f"{path}: cannot read the run record ({exc.strerror})") from None
        except ValueError as exc:
            raise DeftrackError(f"{path}: not a run record (not JSON: {exc})") from None
        if not isinstance(record, dict) or record.get("tool") != PROG:
            raise DeftrackError(f"{path}: not a deftrack-guide run record")
        data = preview_from_record(record, path)
        out = Path(args.out) if args.out else path.with_name(f"{path.stem}_preview_again.png")
        write_png_atomic(out, draw_preview(data))
        print("\n".join(plan_table(record) + outcome_lines({**record, "record_path": str(path)})))
        print(f"preview drawn again: {out}")
        return EXIT_OK

    return run_cli(f"{PROG} show", body)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["show"]:
        return show_main(argv[1:])
    args = parse_args(build_parser(), join_pose_values(argv))

    def body() -> int:
        config = load_config(args.config)
        calibration = args.calibration or config.guide.calibration
        if not calibration and args.source == "demo":
            calibration = str(DEMO_CALIBRATION)
        if not calibration:
            raise DeftrackError("--calibration: required (the hand-eye calibration file from deftrack-calibrate)")
        frame = args.frame
        if frame != "last":
            try:
                frame = int(frame)
            except ValueError:
                frame = -1
            if frame < 0:
                raise DeftrackError(f"--frame: expected a frame index (0, 1, ...) or 'last', got {args.frame!r}")
        interactive = sys.stdin.isatty() and sys.stderr.isatty()
        if args.execute and not args.yes and not interactive:
            raise DeftrackError("--execute without a terminal to confirm on: add --yes to move without asking")
        T_base_flange_capture = None
        if args.capture_flange_pose:
            T_base_flange_capture = parse_pose(args.capture_flange_pose, "--capture-flange-pose")

        printed_plan = False

        def confirm(run) -> bool:
            nonlocal printed_plan
            if not args.json:  # the plan before the first motion, so the operator sees it in time
                doc = {**run.to_dict(), "tracker_result": None if run.result is None else run.result.to_dict()}
                print("\n".join(plan_table(doc)), flush=True)
                printed_plan = True
            return True if args.yes else ask_to_move(run)

        hooks = GuideHooks(confirm=confirm, confirmed_by="--yes" if args.yes else "operator at the terminal",
                           progress=terminal_progress() if sys.stderr.isatty() else None,
                           preview_before_motion=not args.yes)
        replay = Replay(args.rerun, "deftrack-guide", spawn=args.rerun_spawn) if args.rerun else None
        hooks.replay = replay
        try:
            run = run_guide(
                args.source, config, calibration, task=args.task, frame=frame, execute=args.execute,
                robot_backend=args.robot, host=args.host, reader=args.reader, runs_dir=args.runs_dir,
                T_base_flange_capture=T_base_flange_capture, hooks=hooks, allow_untrusted=args.allow_untrusted,
            )
        except KeyboardInterrupt:
            if hooks.run is not None and hooks.run.message:
                print(f"{PROG}: {hooks.run.message}", file=sys.stderr)
            raise
        finally:
            if replay is not None:
                replay.close()
        if args.json:
            doc = run.to_dict()
            doc["record_path"] = run.record_path
            if args.rerun:
                doc["files"]["rerun"] = str(args.rerun)
            print(json.dumps(doc))
        else:
            doc = {**run.to_dict(), "record_path": run.record_path,
                   "tracker_result": None if run.result is None else run.result.to_dict()}
            lines = outcome_lines(doc) if printed_plan else plan_table(doc) + outcome_lines(doc)
            if args.rerun:
                lines.append(f"replay: {args.rerun}")
            print("\n".join(lines))
        return EXIT_OK if run.ok else EXIT_FAILED

    return run_cli(PROG, body)

