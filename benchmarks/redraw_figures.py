"""Draw the figures of finished benchmark runs again, without re-running them.

Each run folder (the ``--out DIR`` of ``cdsp bench lasa|orientation|robottasks|intent``) holds
``results.json`` and ``tasks/`` (:mod:`cdsp.bench.journal`); the figures are drawn from them
by :func:`cdsp.bench.figures.redraw_figures`, which only reads the run. The benchmark is read
from ``DIR/tasks/run.json``.

    python benchmarks/redraw_figures.py benchmarks/results/lasa_all benchmarks/results/intent
    python benchmarks/redraw_figures.py --all benchmarks/results             # every run there
    python benchmarks/redraw_figures.py --all benchmarks/results --out /tmp/fig_check

Without ``--out`` the figures replace those in each run's folder; with ``--out OUT`` they go
to ``OUT/<run folder name>/``. Exits with 2 if a folder holds no complete run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def runs_under(root: Path) -> list[Path]:
    """The run folders directly under ``root`` (those with ``results.json`` and ``tasks/run.json``)."""
    return sorted(p for p in root.iterdir() if (p / "results.json").is_file() and (p / "tasks" / "run.json").is_file())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="*", type=Path, metavar="DIR", help="run folders to redraw")
    parser.add_argument("--all", type=Path, default=None, metavar="ROOT",
                        help="redraw every run folder directly under ROOT (e.g. benchmarks/results)")
    parser.add_argument("--out", type=Path, default=None, metavar="OUT",
                        help="write into OUT/<run folder name>/ instead of into each run folder")
    args = parser.parse_args(argv)
    if args.all is not None and not args.all.is_dir():
        parser.error(f"--all {args.all}: no such folder")
    runs = list(args.runs) + (runs_under(args.all) if args.all is not None else [])
    if not runs:
        parser.error("give run folders, or --all ROOT")

    from cdsp.bench.figures import redraw_figures
    from cdsp.exceptions import CdspError

    status = 0
    for run in runs:
        out = None if args.out is None else args.out / run.resolve().name
        try:
            written = redraw_figures(run, out)
        except CdspError as exc:
            print(f"{run}: {exc}", file=sys.stderr)
            status = 2
            continue
        except (KeyError, ValueError) as exc:  # a results.json or run.json of another layout
            print(f"{run}: not a finished run of this version ({type(exc).__name__}: {exc})", file=sys.stderr)
            status = 2
            continue
        print(f"{run}: wrote {', '.join(str(path) for path in written)}")
    return status


if __name__ == "__main__":
    sys.exit(main())
