"""pick_and_place (lift an object, carry it, turn it 90 degrees about the vertical and put it down), a pose primitive learned from recordings, played on Baxter's right arm (--robot panda|ur5, --arm left: another arm).

By default the primitive is learned from the shipped *synthetic* recordings
(robots/demos/data/pick_and_place.npy, made by demos/record_tasks.py on the simulated arm); give your
own with --data FILE. See robots/demos/pose_task.py for the steps. Writes pick_and_place.html and
prints a summary; exit code 0 when every run converged with every limit kept, 1 when one did
not, 2 on bad input.

    python demos/pick_and_place.py --out demo_out
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from robots.demos import pose_task

add_arguments = pose_task.add_arguments


def run(args: argparse.Namespace) -> int:
    """Run the demo with parsed options; returns the exit code."""
    return pose_task.run_task("pick_and_place", args)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point: ``python demos/pick_and_place.py [options]``."""
    return pose_task.main_for("pick_and_place", None if argv is None else list(argv), __doc__)


if __name__ == "__main__":
    sys.exit(main())
