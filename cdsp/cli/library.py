"""``cdsp library fit`` and ``cdsp library info``: a folder of skills, one model each, and its index.

Only the parser is built here at start-up; :mod:`cdsp.skills` (which needs the ``bench`` extra)
is imported when a command runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cdsp._argument_types import components, positive_float, positive_int
from cdsp.cli._common import EXIT_ERROR, EXIT_FAILED, EXIT_OK, check_destination
from cdsp.cli.fit import _threshold, add_reading_options, reading_keywords
from cdsp.exceptions import UsageError
from cdsp.executor import add_executor_option
from cdsp.methods import NAMES

_SKILLS_HELP = """\
skills: each RECORDING is one skill, named after it:
  a file holding several demonstrations (an .npy stack, an .npz, a bag), a folder whose
  recording files (.csv, .npy, .npz, .bag, ROS 2 bag folders) are the demonstrations of the
  skill, or a ROS 2 bag folder. --lasa NAMES adds bundled LASA motions ('all': the 30).
  The reading options apply to every skill (as for 'cdsp fit').

example:
  cdsp library fit --lasa Angle,Sine,WShape --out skills/
  cdsp library fit recordings/pour.npy recordings/shelf/ --columns px,py,pz,qw,qx,qy,qz \\
      --duration 10 --convert-units cm:m --align-goals --out skills/
  cdsp library info skills/
"""


def register(commands: Any) -> None:
    """Add ``cdsp library`` (``fit``, ``info``) to the ``cdsp`` sub-parsers."""
    library = commands.add_parser("library", help="fit and describe a library of skills (one model per recording set)",
                                  description="A skill library: a folder with one model file per skill and "
                                  "index.json describing them.")  # fmt: skip
    actions = library.add_subparsers(dest="action", metavar="ACTION", required=True)

    fit = actions.add_parser("fit", help="fit one model per skill into LIBDIR",
                             description="Fit one model per skill (each an independent task) into LIBDIR and index "
                             "it: kind, certificate, fit error, reproduction error, fit time. A skill that fails is "
                             "listed with its error; the others are kept. Each finished skill is written at once "
                             "(model file, then index, atomically): Ctrl-C keeps them. An existing library is added "
                             "to (skills of the same name are replaced; a refit that fails keeps the earlier model).",
                             epilog=_SKILLS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    add_skill_arguments(fit)
    fit.add_argument("--method", choices=NAMES, default="cdsp", help="learning method of every skill (default cdsp)")
    fit.add_argument("--components", type=components, default=None, metavar="K|K1,K2|auto",
                     help="Gaussian components, as for 'cdsp fit' (default: cdsp.fit's)")
    fit.add_argument("--gamma", type=positive_float, default=None, metavar="G",
                     help="contraction rate (default: fit's default)")
    fit.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    add_run_arguments(fit)
    fit.set_defaults(handler=_run_fit)

    info = actions.add_parser("info", help="describe the skills of LIBDIR",
                              description="List the skills of LIBDIR: kind, method, K, gamma, certificate, errors, "
                              "fit time; each model file is checked against the index's SHA-256 and loaded "
                              "(its certificate checked) unless --no-check.")  # fmt: skip
    info.add_argument("library", type=Path, metavar="LIBDIR", help="the library folder")
    info.add_argument("--no-check", action="store_true", help="do not load the model files (faster)")
    info.set_defaults(handler=_run_info)  # fmt: skip


def add_skill_arguments(parser: argparse.ArgumentParser) -> None:
    """RECORDING..., --lasa, --out, --kind, --align-goals and the reading options."""
    parser.add_argument("recordings", nargs="*", metavar="RECORDING", type=Path,
                        help="one skill per file or folder of recordings (see below)")
    parser.add_argument("--lasa", metavar="NAMES", default=None,
                        help="bundled LASA motions as skills: comma-separated names, or 'all'")
    parser.add_argument("--out", "-o", type=Path, required=True, metavar="LIBDIR", help="the library folder")
    parser.add_argument("--kind", choices=("position", "orientation", "pose"), default=None,
                        help="what to learn from recordings (default: pose when they hold quaternions, else position)")
    parser.add_argument("--align-goals", action="store_true",
                        help="move each skill's demonstrations onto their mean goal (as 'cdsp fit --align-goals')")
    parser.add_argument("--max-goal-spread", type=_threshold, default=None, metavar="D",
                        help="with --align-goals: largest goal spread accepted [data units]")
    parser.add_argument("--max-goal-angle", type=_threshold, default=None, metavar="RAD",
                        help="with --align-goals: largest spread of final orientations accepted [rad]")
    add_reading_options(parser)  # fmt: skip


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """--jobs, --executor, --resume, --quiet."""
    parser.add_argument("--jobs", type=positive_int, default=2, metavar="N",
                        help="worker processes of the pool, or CPUs of a local Ray (default 2)")
    add_executor_option(parser)
    parser.add_argument("--resume", action="store_true",
                        help="continue a stopped run: keep the skills (and tune folds) already finished from the same "
                        "data and options instead of fitting them again")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bar or per-skill lines")


def skills_from_args(args: argparse.Namespace) -> tuple[list[Any], list[dict[str, Any]]]:
    """The skills the command names, read (and goal-checked) before any fit, and those whose recordings were refused."""
    from cdsp.skills import lasa_skills
    from cdsp.skills.skill import read_skills

    args.executor.check_installed()  # before reading anything
    if not args.recordings and not args.lasa:
        raise UsageError("expected RECORDING files or folders, or --lasa NAMES, got neither")
    if not args.align_goals and (args.max_goal_spread is not None or args.max_goal_angle is not None):
        raise UsageError("--max-goal-spread and --max-goal-angle apply with --align-goals only")
    check_destination(args.out, "--out", folder=True)
    skills, failures = lasa_skills(args.lasa) if args.lasa else [], []
    if args.recordings:
        read, failures = read_skills(args.recordings, kind=args.kind, align_goals=args.align_goals,
                                     max_goal_spread=args.max_goal_spread, max_goal_angle=args.max_goal_angle,
                                     **reading_keywords(args))  # fmt: skip
        skills += read
    for failure in failures:
        print(f"skill {failure['name']} ({failure['source']}) cannot be used: {failure['error']}", file=sys.stderr)
    return skills, failures


def interrupted(command: str, folder: Path, exc: Any) -> int:
    """Report a stopped run: what is kept, and the exit code 128 + the signal's number."""
    from cdsp.skills import read_library

    try:
        n = sum(1 for entry in read_library(folder)["skills"].values() if entry.get("status") == "ok")
    except Exception:  # noqa: BLE001 -- nothing was written yet
        n = 0
    folds = ""
    if exc.done is not None and exc.folder is not None:  # stopped among the tune's folds
        folds = f"{exc.done} of {exc.total} fold(s) finished, kept in {exc.folder}; "
    print(f"cdsp {command}: {exc}: {folds}the library {folder} holds {n} fitted skill(s); run the same command with "
          "--resume to continue", file=sys.stderr, flush=True)  # fmt: skip
    return exc.exit_code


def _run_fit(args: argparse.Namespace) -> int:
    from cdsp.bench.runner import BenchmarkInterrupted
    from cdsp.skills import fit_library

    skills, failures = skills_from_args(args)
    options: dict[str, Any] = {"method": args.method, "seed": args.seed}
    if args.components is not None:
        options["n_components"] = args.components
    if args.gamma is not None:
        options["gamma"] = args.gamma
    print(f"fitting {len(skills)} skill(s) with {args.method} into {args.out} ({_where(args)})", file=sys.stderr)
    try:
        document = fit_library(skills, args.out, options=options, failures=failures, executor=args.executor,
                               jobs=args.jobs, progress=not args.quiet, resume=args.resume)  # fmt: skip
    except BenchmarkInterrupted as exc:
        return interrupted("library fit", args.out, exc)
    names = {skill.name for skill in skills} | {failure["name"] for failure in failures}
    print_table({name: entry for name, entry in document["skills"].items() if name in names})
    failed = [name for name in names if document["skills"][name].get("status") != "ok" or "last_attempt" in document["skills"][name]]
    print(f"library {args.out}: {len(names) - len(failed)} of {len(names)} skill(s) fitted" +
          (f"; failed: {', '.join(sorted(failed))}" if failed else ""))  # fmt: skip
    return EXIT_OK if not failed else EXIT_FAILED


def _where(args: argparse.Namespace) -> str:
    executor = args.executor
    if executor.kind == "pool":
        return f"{args.jobs} worker process(es)"
    return f"local Ray, {args.jobs} CPU(s)" if executor.is_local else f"Ray cluster {executor.address}"


def _run_info(args: argparse.Namespace) -> int:
    from cdsp.exceptions import LibraryError
    from cdsp.skills import load_skill, read_library

    document = read_library(args.library)
    skills = document["skills"]
    problems = []
    if not args.no_check:
        for name, entry in skills.items():
            if "model_file" in entry:
                try:
                    load_skill(args.library, name)
                except LibraryError as exc:
                    problems.append(str(exc))
    print(f"library {args.library}: {len(skills)} skill(s)")
    print_table(skills)
    for name, entry in sorted(skills.items()):
        if "tuning" in entry:
            tuning = entry["tuning"]
            print(f"{name}: tuned by leave-one-out {tuning['score']} over {tuning['folds']} folds, "
                  f"{len(tuning['candidates'])} candidates; chosen {tuning['chosen']}")
    for problem in problems:
        print(f"cdsp library info: error: {problem}", file=sys.stderr)
    if not args.no_check:
        print(f"model files checked: {sum('model_file' in e for e in skills.values()) - len(problems)} loaded with their "
              f"certificates, {len(problems)} refused")  # fmt: skip
    return EXIT_OK if not problems else EXIT_ERROR


def print_table(skills: dict[str, dict[str, Any]]) -> None:
    """One line per skill: what it is, what it guarantees, how well it fits and reproduces."""
    header = f"{'skill':<18} {'kind':<11} {'method':<9} {'K':>3} {'gamma':>6} {'certified':<10} {'fit vRMSE':>10} " \
             f"{'repro DTWD':>11} {'repro SEA':>10} {'ori err':>8} {'converged':<9} {'fit s':>6}  status"
    print(header)
    for name in sorted(skills):
        e = skills[name]
        options = e.get("options", {})
        repro, fit_error = e.get("reproduction_error", {}), e.get("fit_error", {})
        status = e.get("status", "?")
        if status != "ok":
            status = f"FAILED: {e.get('error')}"
        elif "last_attempt" in e:
            status = f"ok (a later fit FAILED: {e['last_attempt'].get('error')})"
        fitted = e.get("fitted", {})
        k = fitted.get("n_components", "-")
        print(f"{name:<18} {e.get('kind', '-'):<11} {str(e.get('method', options.get('method', '-'))):<9} {k!s:>3} "
              f"{_num(fitted.get('gamma'), '.3g'):>6} {_certified(e):<10} {_num(fit_error.get('vrmse')):>10} "
              f"{_num(repro.get('dtwd')):>11} {_num(repro.get('sea')):>10} {_num(repro.get('ori_err')):>8} "
              f"{('yes' if e.get('converged') else 'NO') if status.startswith('ok') else '-':<9} "
              f"{_num(e.get('fit_s'), '.2f'):>6}  {status}")  # fmt: skip


def _certified(entry: dict[str, Any]) -> str:
    certificate = entry.get("certificate")
    if not certificate:
        return "-"
    return "yes" if certificate.get("certified") else "NO"


def _num(value: Any, spec: str = ".4g") -> str:
    return "-" if value is None else format(value, spec)
