"""``cdsp demo NAME [--robot baxter|panda|ur5]``: the robot demos, which live in the separate ``robots`` package.

Only the command line touches ``robots`` (cdsp's library code never imports it). Building
the parser imports the demos' option definitions alone; Pinocchio and meshcat are loaded
when a demo runs. Without cdsp's ``robots`` extra, ``cdsp demo`` says to install it.
"""

from __future__ import annotations

import argparse
from typing import Any

from cdsp.exceptions import MissingExtraError, UsageError


def register(commands: Any) -> None:
    """Add ``demo`` (the robots package's demo commands) to the ``cdsp`` sub-parsers."""
    try:
        from robots.cli import register as register_demos
    except ImportError as exc:  # a MissingExtraError too: robots checks its extra on import
        missing = exc
        parser = commands.add_parser("demo", help="run a robot demo (needs the robots extra)")
        parser.add_argument("arguments", nargs=argparse.REMAINDER)

        def unavailable(args: argparse.Namespace) -> int:
            if isinstance(missing, MissingExtraError):
                raise missing
            raise UsageError(f"the robot demos need the 'robots' package, which cannot be imported ({missing}); "
                             "install cdsp from its source tree (pip install '.[robots]')")  # fmt: skip

        parser.set_defaults(handler=unavailable)
        return
    register_demos(commands)
