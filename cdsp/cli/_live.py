"""``--live`` and ``--live-speed``: the options ``cdsp play`` and every ``cdsp demo`` share for the live view.

The live view itself is :class:`robots.live_view.LiveView` (imported when ``--live`` is
given: building the parser loads nothing). :func:`run_live` starts it before the command's
work, so its URL is printed while the primitive is learned, and stops it when the command
ends, on Ctrl-C too (the command then exits 130, as every cdsp command does).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from cdsp.cli._common import _progress
from cdsp.exceptions import UsageError

#: Slowest and fastest --live-speed (robots.live_view.SPEEDS).
LIVE_SPEEDS = (0.1, 10.0)


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """``--live`` and ``--live-speed``."""
    parser.add_argument("--live", action="store_true",
                        help="stream the runs to a live meshcat view while they are simulated: a server on 127.0.0.1 "
                             "only, whose URL is printed (open it in a browser on this machine); it stops when the "
                             "command ends or on Ctrl-C")  # fmt: skip
    parser.add_argument("--live-speed", type=float, default=None, metavar="X",
                        help=f"with --live: simulated seconds per real second (default 1: real time; "
                             f"{LIVE_SPEEDS[0]:g} to {LIVE_SPEEDS[1]:g})")  # fmt: skip


def check_live(args: argparse.Namespace) -> None:
    """Refuse ``--live-speed`` without ``--live``, or out of range (one line, exit 2).

    Raises:
        UsageError: naming the option.
    """
    speed = getattr(args, "live_speed", None)
    if speed is None:
        return
    if not getattr(args, "live", False):
        raise UsageError(f"--live-speed {speed:g}: it sets the pace of the live view; add --live, or drop --live-speed")
    if not (math.isfinite(speed) and LIVE_SPEEDS[0] <= speed <= LIVE_SPEEDS[1]):
        raise UsageError(f"--live-speed {speed:g}: expected {LIVE_SPEEDS[0]:g} to {LIVE_SPEEDS[1]:g} (1: real time)")


def run_live(
    run: Callable[[argparse.Namespace], int],
    args: argparse.Namespace,
    check: Callable[[argparse.Namespace], object] | None = None,
) -> int:
    """Run a playback command; with ``--live`` inside a live view, given to it as ``args.live_view`` (else None).

    ``check``: the command's own checks of its options (default ``--robot`` and ``--arm``), run
    before the server starts with ``--live``, so that bad input is one line (exit 2) there too.
    """
    check_live(args)
    if not getattr(args, "live", False):
        args.live_view = None
        return run(args)
    if check is None:
        from cdsp.cli.play import check_robot as check

    check(args)  # a wrong option: one line before the server starts
    # Without the robots extra: MissingExtraError, one line.
    from robots.live_view import LiveView

    speed = 1.0 if args.live_speed is None else args.live_speed
    with LiveView(speed=speed) as view:
        _progress(f"live view: {view.url} (on 127.0.0.1 only: open it in a browser on this machine; the runs play at "
                  f"{speed:g}x real time; Ctrl-C stops)")  # fmt: skip
        args.live_view = view
        return run(args)
