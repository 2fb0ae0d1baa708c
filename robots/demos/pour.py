"""pour (carry a bottle over a cup while tilting it 80 degrees), a pose primitive learned from recordings, played on Baxter's right arm (--robot panda|ur5, --arm left: another arm).

By default the primitive is learned from the shipped *synthetic* recordings
(robots/demos/data/pour.npy, made by demos/record_tasks.py on the simulated arm); give your
own with --data FILE. See robots/demos/pose_task.py for the steps. Writes pour.html and
prints a summary; exit code 0 when every run converged with every limit kept, 1 when one did
not, 2 on bad input.

    python demos/pour.py --out demo_out
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from robots.demos import pose_task

add_arguments = pose_task.add_arguments


def run(args: argparse.Namespace) -> int:
    """Run the demo with parsed options; returns the exit code."""
    return pose_task.run_task("pour", args)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point: ``python demos/pour.py [options]``."""
    return pose_task.main_for("pour", None if argv is None else list(argv), __doc__)


if __name__ == "__main__":
    sys.exit(main())
