"""Command-line options of the demos, kept apart so the ``cdsp`` parser can be built without
loading Pinocchio or meshcat (the demo modules import them)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from cdsp.cli._common import PLAYBACK_EXIT_CODES as EXIT_CODES  # noqa: F401  (the demos' --help states them)
from cdsp.cli._common import _one_line, check_destination
from cdsp.cli._live import add_live_arguments, run_live
from cdsp.cli.play import (
    add_place_argument,
    add_robot_arguments,
    add_tick_arguments,
    check_extent,
    check_robot,
)
from cdsp.exceptions import CdspError


def _lasa_shape(text: str) -> str:
    """``--shape``: one of the LASA motions, checked against :mod:`cdsp.datasets.lasa` (which loads
    SciPy) when the option is read, not when the parser is built (as ``choices`` would)."""
    from cdsp.datasets.lasa import LASA_SHAPES

    if text not in LASA_SHAPES:
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(map(repr, LASA_SHAPES))})")
    return text


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Options every demo has."""
    add_robot_arguments(parser)
    parser.add_argument("--out", default="demo_out", help="folder for the HTML file (default demo_out)")
    parser.add_argument("--no-html", action="store_true", help="do not write the HTML file")
    parser.add_argument("--fast", action="store_true", help="quick fit (one K, no refinement) and coarse meshes: for tests")
    parser.add_argument("--compiled", action="store_true",
                        help="evaluate the learned field in the control tick through its generated C code "
                             "(cdsp export, built with the system C compiler) instead of Python; the time law "
                             "stays in Python around it (with --untimed-field: the compiled field alone)")
    add_tick_arguments(parser)
    add_live_arguments(parser)


def check_out(args: argparse.Namespace) -> None:
    """Refuse an unknown --robot or --arm, an --out folder (unless --no-html) or a --save-trajectory file that
    cannot be written, before any work."""
    check_robot(args)
    check_extent(args)
    if not args.no_html:
        check_destination(Path(args.out), "--out", folder=True)
    if getattr(args, "save_trajectory", None) is not None:
        check_destination(args.save_trajectory, "--save-trajectory", example="runs.csv")


def print_saved(result: object, args: argparse.Namespace) -> None:
    """With ``--save-trajectory FILE``: write the runs' joint trajectories (:func:`robots.scenarios.save_trajectories`), say where."""
    if getattr(args, "save_trajectory", None) is None:
        return
    from robots.scenarios import save_trajectories

    written = save_trajectories(result, args.save_trajectory)
    print(f"  trajectories: {written} (t, q, qdot of each run, closed loop and toppra-retimed)")


def exit_code(run: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """Run a demo as a script (with ``--live`` in a live view: :func:`cdsp.cli._live.run_live`): a usage or
    cdsp error is one line on stderr and exit code 2, Ctrl-C one line and 130."""
    try:
        return run_live(run, args, check=check_out)
    except CdspError as error:  # UsageError included
        print(f"error: {_one_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def add_draw_arguments(parser: argparse.ArgumentParser) -> None:
    """The draw demo's options."""
    parser.add_argument("--shape", default="Sshape", type=_lasa_shape, metavar="SHAPE", help="LASA shape (default Sshape)")
    parser.add_argument("--size", type=float, default=None,
                        help="largest extent of the drawing [m] (default 0.2 times the arm's task scale, robots/arms.py)")
    add_common_arguments(parser)


def add_pose_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the pose demos (pour, pick_and_place, insert_wire)."""
    parser.add_argument("--data", default=None, help="your own recordings (.npy/.npz/.csv/bag); default: the shipped synthetic ones")
    parser.add_argument(
        "--columns", default=None,
        help="column layout of --data (default: t,px,py,pz,qw,qx,qy,qz for 8 columns, px,py,pz,qw,qx,qy,qz for 7)",
    )  # fmt: skip
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per demonstration for files without time (default 10)")
    parser.add_argument("--extent", type=float, default=None,
                        help="largest extent of the motion in the arm's workspace [m] (default 0.35 times the arm's "
                             "task scale, robots/arms.py)")  # fmt: skip
    add_place_argument(parser, "auto: your --data is searched (units, turn, scale, position) for a placement the arm "
                               "reaches with margin; the shipped recordings go to the task's place")
    add_common_arguments(parser)
