"""Command-line pieces every benchmark suite shares: ``--resume`` and what ``--help`` says about
task files, resuming and interruption. Each suite builds its own parser (``register``)."""

from __future__ import annotations

import argparse

#: What ``--help`` says about task files, --resume and interruption.
EPILOG = (
    "Each finished task is written to DIR/tasks/ as it finishes; --resume continues a stopped run "
    "of the same configuration (and refuses another one), and a new run first moves an earlier "
    "run's results to DIR/previous/. SIGINT (Ctrl-C) or SIGTERM stops a run within about a second, "
    "keeping the finished tasks and writing DIR/results.json with \"complete\": false. Exit codes: "
    "0 done, 2 bad input, 130 stopped by SIGINT, 143 stopped by SIGTERM."
)


def add_resume_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--resume`` to a suite's parser (every suite has it)."""
    parser.add_argument("--resume", action="store_true",
                        help="continue the stopped run in DIR: reuse its finished tasks (DIR/tasks/) if its "
                        "configuration is this one, refuse otherwise")  # fmt: skip
    parser.epilog = EPILOG
