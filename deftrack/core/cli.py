"""What every command-line tool shares: the ``-v``/``-q`` options, logging to standard error and
one-line user errors."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

import numpy as np

from deftrack.core.errors import DeftrackError
from deftrack.core.interrupts import restore_interrupts
from deftrack.core.transforms import pose_vector_to_matrix

#: Exit codes: 0 done, 1 ran but the outcome is negative (checks failed, stopped, nothing found),
#: 2 bad input or set-up, 130 interrupted (Ctrl-C).
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

#: The exit codes as every command's help lists them.
EXIT_CODES_HELP = """exit codes:
  0    done (a dry run whose checks passed, a motion executed, frames tracked)
  1    ran, but the outcome is negative (checks failed, motion stopped, nothing found, not confirmed)
  2    bad input or set-up (one line on standard error says which file, option or value)
  130  interrupted (Ctrl-C); files written so far are whole, and an --out folder says it is incomplete"""

#: Log levels by verbosity: ``-q`` errors only, default warnings, ``-v`` info, ``-vv`` debug.
_LEVELS = (logging.ERROR, logging.WARNING, logging.INFO, logging.DEBUG)


def setup_logging(verbosity: int) -> None:
    """Log to standard error at ``verbosity``: -1 errors only, 0 warnings, 1 info, 2 and more debug."""
    level = _LEVELS[max(-1, min(verbosity, 2)) + 1]
    logging.basicConfig(stream=sys.stderr, level=level, format="%(levelname)s %(name)s: %(message)s", force=True)


def add_common_options(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the options every command has: ``-v/--verbose`` (a counter) and ``-q/--quiet``."""
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="more log output on standard error (-v info, -vv debug)")
    parser.add_argument("-q", "--quiet", action="store_true", help="log errors only")
    return parser


#: The command-line options (of every tool) that take a UR pose vector as one comma-separated word.
POSE_OPTIONS = ("--flange-pose", "--tcp-offset", "--capture-flange-pose")


def join_pose_values(argv: Sequence[str], options: Sequence[str] = POSE_OPTIONS) -> list[str]:
    """``argv`` with a pose option and its comma-separated value joined (``--flange-pose=-0.4,0.1,...``).

    argparse takes a word such as ``-0.4,0.1,0.5,3.14,0,0`` for an option of its own (only a single
    number counts as negative), so a pose with a negative x would be refused as a missing value."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        word = argv[i]
        if word in options and i + 1 < len(argv) and argv[i + 1].startswith("-") and "," in argv[i + 1]:
            out.append(f"{word}={argv[i + 1]}")
            i += 2
            continue
        out.append(word)
        i += 1
    return out


def parse_pose(values: str | Sequence[str] | None, option: str = "--flange-pose") -> np.ndarray:
    """(4, 4) transform of a UR pose vector x, y, z (m), rx, ry, rz (rad) given to ``option``, written
    ``x,y,z,rx,ry,rz`` or as six separate words; anything else is one :class:`DeftrackError` line naming
    ``option``."""
    text = values if isinstance(values, str) else " ".join(values or [])
    parts = [p for p in text.replace(",", " ").split() if p]
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        numbers = []
    if len(numbers) != 6 or not all(np.isfinite(numbers)):
        raise DeftrackError(f"{option}: expected 6 numbers x,y,z,rx,ry,rz (m, rad, robot base frame), got {text!r}")
    return pose_vector_to_matrix(np.asarray(numbers))


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None,
               default_verbosity: int = 0) -> argparse.Namespace:
    """Parse ``argv`` with ``parser`` (which has :func:`add_common_options`) and set up logging.

    ``default_verbosity`` is the level without ``-v``/``-q`` (0 warnings; 1 info for a command that
    reports progress by logging); each ``-v`` adds one, ``-q`` leaves errors only.
    """
    args = parser.parse_args(argv)
    setup_logging(-1 if args.quiet else default_verbosity + args.verbose)
    return args


def run_cli(prog: str, body: Callable[[], int]) -> int:
    """Run ``body``; a user error becomes one line on standard error and exit code 2, no traceback.

    Ctrl-C raises ``KeyboardInterrupt`` again from here on (a command line's entry may have made it a
    quiet exit while the libraries loaded): the body decides where it stops, and the arm is stopped.
    """
    restore_interrupts()
    try:
        return body()
    except DeftrackError as exc:
        msg = " ".join(str(exc).split())
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # Standard output was closed early (e.g. piped into `head`); not an error of ours.
        return EXIT_OK
