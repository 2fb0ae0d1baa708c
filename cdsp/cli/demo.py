"""``cdsp demo NAME``: the Baxter demos, which live in the separate ``robots`` package.

Only the command line touches ``robots`` (cdsp's library code never imports it). Building
the parser imports the demos' option definitions alone; Pinocchio and meshcat are loaded
when a demo runs. Without the ``robots`` package installed, ``cdsp demo`` says so.
"""

from __future__ import annotations

import argparse
from typing import Any

from cdsp.cli._common import UsageError


def register(commands: Any) -> None:
    """Add ``demo`` (the robots package's demo commands) to the ``cdsp`` sub-parsers."""
    try:
        from robots.cli import register as register_demos
    except ImportError as exc:
        missing = exc
        parser = commands.add_parser("demo", help="run a Baxter demo (needs the robots package)")
        parser.add_argument("arguments", nargs=argparse.REMAINDER)

        def unavailable(args: argparse.Namespace) -> int:
            raise UsageError(f"the Baxter demos need the 'robots' package, which cannot be imported ({missing}); "
                             "install cdsp from its source tree (pip install .)")  # fmt: skip

        parser.set_defaults(handler=unavailable)
        return
    register_demos(commands)
