"""``cdsp tune``: choose each skill's method, K and gamma by leave-one-demonstration-out reproduction error.

The chosen candidate is refitted on all demonstrations and saved into the library, with the
table of candidates in its index entry (:mod:`cdsp.skills.tuning`).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from cdsp._argument_types import method_list, name_list
from cdsp.cli._common import EXIT_FAILED, EXIT_OK
from cdsp.cli.library import (
    _SKILLS_HELP,
    _where,
    add_run_arguments,
    add_skill_arguments,
    interrupted,
    print_table,
    skills_from_args,
)


def register(commands: Any) -> None:
    """Add ``cdsp tune`` to the ``cdsp`` sub-parsers."""
    tune = commands.add_parser(
        "tune", help="choose K, gamma and method per skill by held-out reproduction error, refit and save",
        description="For every skill, every candidate (method x K x gamma) and every demonstration: fit on the "
        "other demonstrations and reproduce the held-out one from its start (one task each). The candidate with "
        "the least mean held-out error (without a failed or unconverged fold) is refitted on all demonstrations "
        "into the library LIBDIR; the table of candidates is printed and kept in LIBDIR/index.json.",
        epilog=_SKILLS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    add_skill_arguments(tune)
    tune.add_argument("--methods", type=method_list, default=["cdsp"], metavar="M1,M2",
                      help="candidate methods (default cdsp)")
    tune.add_argument("--components", type=_integers, default=[6, 8, 10], metavar="K1,K2",
                      help="candidate numbers of Gaussian components (default 6,8,10: cdsp fit's candidates)")
    tune.add_argument("--gammas", type=_numbers, default=[0.5, 1.0, 2.0], metavar="G1,G2",
                      help="candidate contraction rates (default 0.5,1,2)")
    tune.add_argument("--score", choices=("dtwd", "sea", "ori_err"), default=None,
                      help="held-out error to minimise: dtwd (DTW distance, default), sea (swept error area), "
                      "ori_err (mean angle; the default for orientation skills)")
    tune.add_argument("--seed", type=int, default=0, help="random seed of every fit (default 0)")
    add_run_arguments(tune)
    tune.set_defaults(handler=_run_tune)  # fmt: skip


def _integers(text: str) -> list[int]:
    try:
        values = [int(part) for part in name_list(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}") from None
    if any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers, got {text!r}")
    return values


def _numbers(text: str) -> list[float]:
    import math

    try:
        values = [float(part) for part in name_list(text)]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive numbers, got {text!r}") from None
    if any(not math.isfinite(v) or v <= 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated positive numbers, got {text!r}")
    return values


def _run_tune(args: argparse.Namespace) -> int:
    from cdsp.bench.runner import BenchmarkInterrupted
    from cdsp.skills import candidate_grid, tune_library

    candidates = candidate_grid(args.methods, args.components, args.gammas)
    skills, failures = skills_from_args(args)
    folds = sum(len(skill.demos) for skill in skills if len(skill.demos) >= 2)
    print(f"tuning {len(skills)} skill(s): {len(candidates)} candidates x {folds} fold(s) = {len(candidates) * folds} "
          f"fits, then one refit per skill ({_where(args)})", file=sys.stderr)  # fmt: skip
    try:
        document = tune_library(skills, args.out, candidates=candidates, score=args.score, seed=args.seed, failures=failures,
                                executor=args.executor, jobs=args.jobs, progress=not args.quiet,
                                resume=args.resume)  # fmt: skip
    except BenchmarkInterrupted as exc:
        return interrupted("tune", args.out, exc)
    names = [skill.name for skill in skills] + [failure["name"] for failure in failures]
    for name in names:
        tuning = document["skills"][name].get("tuning")
        if tuning:
            print(f"\n{name}: held-out {tuning['score']} over {tuning['folds']} folds (lower is better)")
            print(candidate_lines(tuning["candidates"]))
    print()
    print_table({name: document["skills"][name] for name in names})
    failed = [n for n in names if document["skills"][n].get("status") != "ok" or "last_attempt" in document["skills"][n]]
    print(f"library {args.out}: {len(names) - len(failed)} of {len(names)} skill(s) tuned and saved" +
          (f"; failed: {', '.join(failed)}" if failed else ""))  # fmt: skip
    return EXIT_OK if not failed else EXIT_FAILED


def candidate_lines(rows: list[dict[str, Any]]) -> str:
    """The table of candidates, best first."""
    lines = [f"  {'rank':>4}  {'candidate':<28} {'mean':>10}  {'per fold':<40} notes"]
    for row in sorted(rows, key=lambda r: r["rank"]):
        folds = " ".join("fail" if s is None else f"{s:.4g}" for s in row["scores"])
        notes = []
        if row["failed_folds"]:
            notes.append(f"{row['failed_folds']} failed ({'; '.join(row['errors'])[:80]})")
        if row["unconverged_folds"]:
            notes.append(f"{row['unconverged_folds']} not converged")
        mark = " <- chosen" if row["rank"] == 1 else ""
        mean = "inf" if row["mean"] is None else format(row["mean"], ".4g")  # inf is stored as null in the index
        lines.append(f"  {row['rank']:>4}  {row['label']:<28} {mean:>10}  {folds:<40} {', '.join(notes)}{mark}")
    return "\n".join(lines)
