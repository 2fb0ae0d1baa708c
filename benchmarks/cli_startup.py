"""Start-up time of the ``cdsp`` command line: the wall time of each ``--help``.

Each command's ``--help`` runs in a fresh subprocess (``python -m cdsp.cli ... --help``, the
interpreter of this script), several times; the median wall time is kept. The target is under
0.5 s for every command. ::

    python benchmarks/cli_startup.py                      # measure, write the "after" entry
    python benchmarks/cli_startup.py --label before       # measure, write a labelled baseline

Writes (or updates) ``benchmarks/results/cli_startup.json``: one entry per label, each with the
commit measured (``git rev-parse HEAD``, plus ``dirty`` when the tree has changes), the
per-command medians [s] and the target. Other labels already in the file are kept, so a
baseline measured before a change stays beside the measurement after it. Wall times depend on
the machine and its load: run it on an idle machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

TARGET_S = 0.5

#: Every command whose ``--help`` is measured, as the words after ``cdsp``.
COMMANDS: tuple[tuple[str, ...], ...] = (
    (),
    ("fit",),
    ("rollout",),
    ("info",),
    ("play",),
    ("demo",),
    ("demo", "draw"),
    ("demo", "pour"),
    ("demo", "pick_and_place"),
    ("demo", "insert_wire"),
    ("bench",),
    ("bench", "lasa"),
    ("bench", "orientation"),
    ("bench", "robottasks"),
    ("bench", "intent"),
)

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "cli_startup.json"


def time_help(words: tuple[str, ...], repeats: int) -> float:
    """Median wall time [s] of ``cdsp WORDS --help`` over ``repeats`` fresh processes."""
    command = [sys.executable, "-m", "cdsp.cli", *words, "--help"]
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        done = subprocess.run(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, check=False)
        times.append(time.perf_counter() - start)
        if done.returncode != 0:
            raise SystemExit(f"cdsp {' '.join(words)} --help exited {done.returncode}: {done.stderr.decode().strip()}")
    return statistics.median(times)


def _git(*arguments: str) -> str:
    try:
        return subprocess.run(["git", *arguments], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def measure(repeats: int) -> dict[str, object]:
    """One entry of the results: the commit, the machine and every command's median [s]."""
    medians = {}
    for words in COMMANDS:
        name = " ".join(("cdsp", *words, "--help"))
        medians[name] = round(time_help(words, repeats), 4)
        print(f"{name:<40} {medians[name]:7.3f} s", flush=True)
    return {
        "commit": _git("rev-parse", "HEAD"),
        "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "repeats": repeats,
        "median_s": medians,
        "slowest_s": max(medians.values()),
        "all_under_target": max(medians.values()) < TARGET_S,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--label", default="after", help="name of this measurement in the JSON file (default after)")
    parser.add_argument("--repeats", type=int, default=7, help="runs per command; the median is kept (default 7)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON file to update (default {DEFAULT_OUT.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    results: dict[str, object] = {}
    if args.out.exists():
        results = json.loads(args.out.read_text())
    results["target_s"] = TARGET_S
    results["unit"] = "seconds (median subprocess wall time of `cdsp ... --help`)"
    results[args.label] = measure(args.repeats)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
