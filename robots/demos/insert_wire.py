"""insert_wire (bring a wire end to a socket, pitch the gripper, push it in 4 cm), a pose primitive learned from recordings, played on Baxter's right arm (--robot panda|ur5, --arm left: another arm).

By default the primitive is learned from the shipped *synthetic* recordings
(robots/demos/data/insert_wire.npy, made by demos/record_tasks.py on the simulated arm); give your
own with --data FILE. See robots/demos/pose_task.py for the steps. Writes insert_wire.html and
prints a summary; exit code 0 when every run converged with every limit kept, 1 when one did
not, 2 on bad input.

    python demos/insert_wire.py --out demo_out
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from robots.demos import pose_task

add_arguments = pose_task.add_arguments


def run(args: argparse.Namespace) -> int:
    """Run the demo with parsed options; returns the exit code."""
    return pose_task.run_task("insert_wire", args)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point: ``python demos/insert_wire.py [options]``."""
    return pose_task.main_for("insert_wire", None if argv is None else list(argv), __doc__)


if __name__ == "__main__":
    sys.exit(main())
