"""``cdsp demo ...``: the demos on the command line (wired into cdsp's CLI by its ``register``).

    cdsp demo draw --shape Sshape --out demo_out       # the main job (Baxter's right arm)
    cdsp demo draw --robot panda --out demo_out        # the same on a Franka Panda (or ur5; baxter --arm left)
    cdsp demo pour --data ../shared/data/robottasks/pouring.npy --out demo_out
    cdsp demo pick_and_place --out demo_out
    cdsp demo insert_wire --out demo_out

Building the parser imports only the option definitions; a demo's module (Pinocchio,
meshcat, ...) is imported when that demo runs.
"""

from __future__ import annotations

import argparse
import importlib
from typing import Any

from cdsp.cli._live import run_live
from robots.demos import DEMOS, options

_HELP = {
    "draw": "the robot (default Baxter) writes a LASA handwriting shape on a table (the main job)",
    "pour": "pour: a pose primitive from recorded poses (shipped synthetic ones, or --data FILE)",
    "pick_and_place": "pick and place: a pose primitive from recorded poses",
    "insert_wire": "insert a wire: a pose primitive from recorded poses",
}


def _run(args: argparse.Namespace) -> int:
    module = importlib.import_module(f"robots.demos.{args.demo}")
    return int(run_live(module.run, args, check=options.check_out))  # with --live inside a live view (cdsp.cli._live)


def register(subparsers: Any) -> None:
    """Add ``demo`` with one sub-command per demo; each sets ``handler`` (args -> exit code)."""
    parser = subparsers.add_parser(
        "demo", help="run a robot demo (Baxter, Panda, UR5): playback, a push, a goal change; writes a standalone HTML file",
        description="Run a demo on a simulated arm (--robot baxter|panda|ur5, default baxter). Each writes "
                    "<out>/<demo>.html (open it in a browser) and prints a summary.",
        epilog=options.EXIT_CODES,
    )  # fmt: skip
    demos = parser.add_subparsers(dest="demo", metavar="DEMO", required=True)
    for name in DEMOS:
        sub = demos.add_parser(name, help=_HELP[name], description=_HELP[name], epilog=options.EXIT_CODES)
        (options.add_draw_arguments if name == "draw" else options.add_pose_arguments)(sub)
        sub.set_defaults(handler=_run)


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m robots.cli demo draw ...``."""
    parser = argparse.ArgumentParser(prog="robots")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return options.exit_code(args.handler, args)


if __name__ == "__main__":
    raise SystemExit(main())
