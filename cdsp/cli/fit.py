"""``cdsp fit``: learn a primitive from recording files or a LASA motion and save it."""

from __future__ import annotations

import argparse
import inspect
import json
import os
import time
from pathlib import Path
from typing import Any

from cdsp._argument_types import components, positive_float
from cdsp.cli._common import (
    EXIT_OK,
    _certificate,
    _certified_margin,
    _components_text,
    _fmt,
    _goal_spread_rows,
    _print_rows,
    _progress,
    _region_rows,
    _solver_rows,
    _timing_row,
    _warp_rows,
    check_destination,
)
from cdsp.exceptions import UsageError
from cdsp.methods import NAMES

_KINDS = ("position", "orientation", "pose")

_DEMO_FILES_HELP = """\
demonstration files (see docs/recordings.md for every format, with examples):
  One file per demonstration, or a stack of them. The columns are declared, never guessed:
  a CSV header names them (t, px, py, pz, qw, qx, qy, qz, and the usual variants such as
  time, x, y, z, position.x, orientation.w), or --columns declares them. Without either,
  a table of 3 or 4 columns is t, x1..xd: column 0 is time t [s] (strictly increasing),
  columns 1..d are the positions x1..xd (any unit, e.g. mm or m; the model uses the same
  unit). Velocities are computed from the positions; every demonstration must end at the
  same goal (or pass --align-goals).
    .csv       comma-separated numbers, one sample per line, a header line naming the columns
    .npy       an array (n, c), or a stack (n_demos, n, c) of demonstrations
    .npz       arrays "t" (n,) and "x" or "position" (n, d) [and "quaternion_wxyz" or
               "quaternion_xyzw" (n, 4)], or a single array as .npy
    .bag       ROS 1 bag; a ROS 2 bag folder (or its .db3/.mcap): a PoseStamped,
               TransformStamped or Pose topic (--topic)
  Files without timestamps need a declared clock: --rate HZ or --duration S.

example (the robottasks recordings: 9 demonstrations x 1000 samples x px,py,pz,qw,qx,qy,qz
in cm, no timestamps):
  cdsp fit pouring.npy --columns px,py,pz,qw,qx,qy,qz --duration 10 --convert-units cm:m \\
      --kind pose --align-goals -o pouring.json
"""

_LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
    fit = commands.add_parser(
        "fit",
        help="learn a primitive from demonstrations and save it",
        description="Learn a position, orientation or pose primitive from recorded "
        "demonstrations and save it to a versioned JSON model file (written atomically; "
        "nothing is written when reading or fitting fails).",
        epilog=_DEMO_FILES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    fit.add_argument("demo_files", nargs="*", metavar="RECORDING", type=Path,
                     help="recording files (.csv, .npy, .npz, .bag, ROS 2 bag folders)")
    fit.add_argument("--lasa", metavar="SHAPE",
                     help="use the 7 demonstrations of a bundled LASA motion instead of files")
    fit.add_argument("-o", "--output", required=True, type=Path, metavar="MODEL",
                     help="model file to write, e.g. model.json")
    fit.add_argument("--kind", choices=_KINDS, default=None,
                     help="what to learn (default: pose when every recording holds "
                     "quaternions, else position)")
    fit.add_argument("--method", choices=NAMES, default="cdsp",
                     help="cdsp: learned constant contraction metric (default); cdsp-traj: cdsp "
                     "refitted to its reproductions; cdsp-warp: cdsp in learned coordinates (the "
                     "most accurate on LASA); cdsp-sd: state-dependent metric, certified on a region; "
                     "seds: metric fixed to the identity; gmr: unconstrained regression, no "
                     "convergence guarantee")
    fit.add_argument("--warp-option", action="append", type=_option, default=[], metavar="NAME=VALUE",
                     help="cdsp-warp only, repeatable: one of cdsp.learn.options.WarpOptions, e.g. "
                     "refit_rate=1 (never refit a model too slow from starts around the goal; default 2: at twice gamma); "
                     "VALUE is a number, true/false, a JSON list such as [0.5,1], or a word")
    fit.add_argument("--sd-option", action="append", type=_option, default=[], metavar="NAME=VALUE",
                     help="cdsp-sd only, repeatable: one of cdsp.learn.options.StateDependentOptions, "
                     "e.g. region_margin=0.5")
    fit.add_argument("--components", type=components, default=None, metavar="K|K1,K2|auto",
                     help="number of Gaussian components K; candidates K1,K2,... (the best "
                     "reproduction is kept); or 'auto' to choose K by BIC (default: "
                     "cdsp.fit's default)")
    fit.add_argument("--gamma", type=positive_float, default=None, metavar="G",
                     help="contraction rate (default: fit's default)")
    fit.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    fit.add_argument("--align-goals", action="store_true",
                     help="move demonstrations that end at different goals onto their mean "
                     "goal (within --max-goal-spread / --max-goal-angle) instead of refusing them")
    fit.add_argument("--max-goal-spread", type=_threshold, default=None, metavar="D",
                     help="largest goal spread --align-goals accepts [data units after "
                     "--convert-units; 'inf' for any] (default: 10%% of the motion's size)")
    fit.add_argument("--max-goal-angle", type=_threshold, default=None, metavar="RAD",
                     help="largest spread of the final orientations --align-goals accepts "
                     "[rad] (default 0.35)")
    fit.add_argument("--no-timing", action="store_true",
                     help="orientation and pose: reproduce at the fields' own speed "
                     "instead of the demonstrations' time law (cdsp.timing.time_law)")
    fit.add_argument("-v", "--verbose", action="store_true", help="show the solver's output")

    add_reading_options(fit)
    fit.set_defaults(handler=_run_fit)  # fmt: skip


def add_reading_options(parser: argparse.ArgumentParser) -> None:
    """The options that say how recordings are read and cleaned (``cdsp fit``, ``cdsp library fit``, ``cdsp tune``)."""
    reading = parser.add_argument_group("reading the recordings")
    reading.add_argument("--columns", metavar="NAMES",
                         help="declared columns, e.g. t,px,py,pz,qw,qx,qy,qz ('_' skips a "
                         "column); replaces a CSV header's names")
    reading.add_argument("--quaternion-order", choices=("wxyz", "xyzw"), default=None,
                         help="order of numbered quaternion columns (q0..q3)")
    reading.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), default="s",
                         help="unit of the time column (default s)")
    clock = reading.add_mutually_exclusive_group()
    clock.add_argument("--rate", type=positive_float, metavar="HZ",
                       help="uniform clock of files without timestamps, in samples per second")
    clock.add_argument("--duration", type=positive_float, metavar="S",
                       help="uniform clock of files without timestamps: seconds per recording")
    reading.add_argument("--topic", help="bag topic to read (default: the only pose topic)")
    reading.add_argument("--bag-clock", choices=("auto", "header", "bag"), default="auto",
                         help="bag time: message header stamps, or receive times (default: "
                         "header stamps unless they are all zero)")

    steps = parser.add_argument_group("preprocessing (each step is reported)")
    steps.add_argument("--convert-units", type=_unit_conversion, default=None, metavar="FROM:TO",
                       help="convert positions, e.g. cm:m (units m, cm, mm)")
    steps.add_argument("--resample", choices=("auto", "always", "never"), default="auto",
                       help="put recordings on a uniform clock: auto (when steps are uneven, "
                       "missing or repeated; default), always, never")
    steps.add_argument("--dt", type=positive_float, default=None,
                       help="step of the uniform clock [s] (default: the median step)")
    steps.add_argument("--trim", action="store_true",
                       help="cut the still parts at the start and the end")
    steps.add_argument("--smooth", type=positive_float, default=None, metavar="HZ",
                       help="Kalman/RTS smoothing with this cutoff frequency, e.g. 2")
    steps.add_argument("--normalize-quaternions", action="store_true",
                       help="divide quaternions by their norm instead of refusing non-unit ones")  # fmt: skip


def reading_keywords(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of :func:`cdsp.recordings.read_recordings` from :func:`add_reading_options`' options."""
    from cdsp.recordings import Preprocessing, UniformClock

    clock = None
    if args.rate is not None:
        clock = UniformClock(rate_hz=args.rate)
    elif args.duration is not None:
        clock = UniformClock(duration_s=args.duration)
    preprocessing = Preprocessing(
        position_scale=1.0 if args.convert_units is None else args.convert_units,
        resample=args.resample, dt=args.dt, normalize_quaternions=args.normalize_quaternions,
        trim=args.trim, smooth_hz=args.smooth,
    )
    return dict(preprocessing=preprocessing, columns=args.columns, quaternion_order=args.quaternion_order,
                time_unit=args.time_unit, clock=clock, topic=args.topic, bag_clock=args.bag_clock)  # fmt: skip


def _threshold(text: str) -> float:
    if text.strip().lower() in ("inf", "infinity", "none"):
        return float("inf")
    return positive_float(text)


def _unit_conversion(text: str) -> float:
    source, _, target = text.partition(":")
    if source not in _LENGTH_UNITS or target not in _LENGTH_UNITS:
        raise argparse.ArgumentTypeError(
            f"expected FROM:TO with units {', '.join(_LENGTH_UNITS)} (e.g. cm:m), got {text!r}"
        )
    return _LENGTH_UNITS[source] / _LENGTH_UNITS[target]


def _run_fit(args: argparse.Namespace) -> int:
    from cdsp.io import save

    if args.lasa and args.demo_files:
        raise UsageError("give demonstration files or --lasa SHAPE, not both")
    if not args.lasa and not args.demo_files:
        raise UsageError("expected demonstration files or --lasa SHAPE, got neither")
    if not args.align_goals and (args.max_goal_spread is not None or args.max_goal_angle is not None):
        raise UsageError("--max-goal-spread and --max-goal-angle apply with --align-goals only")
    check_destination(args.output, "-o")  # before reading and fitting: a refused path wastes no work
    if args.lasa:
        from cdsp.datasets.lasa import load_lasa, resolve_shapes

        if args.kind not in (None, "position"):
            raise UsageError(f"LASA motions are 2-D positions: --kind {args.kind} does not apply")
        shape = resolve_shapes([args.lasa])[0]
        demos = load_lasa(shape)  # goals checked (and aligned on request) by the fit
        kind, source = "position", f"LASA {shape}"
    else:
        demos, report = _read(args)
        kind, source = report.kind, f"{len(args.demo_files)} file(s)"
        print("\n".join(report.lines()))
    options: dict[str, Any] = {"seed": args.seed, "method": args.method}
    if args.components is not None:
        options["n_components"] = args.components
    if args.gamma is not None:
        options["gamma"] = args.gamma
    for flag, given, key in (("--warp-option", args.warp_option, "warp_options"), ("--sd-option", args.sd_option, "sd_options")):
        if given and kind != "position":
            raise UsageError(f"{flag} applies to position primitives (--method cdsp-warp or cdsp-sd) only")
        if given:
            options[key] = dict(given)  # the fit refuses unknown names and bad values, naming them
    if args.align_goals:  # the fit aligns (the rule the reader checked) and records the spread in the model
        options["align_goals"] = True
        if args.max_goal_spread is not None and kind != "orientation":
            options["max_goal_spread"] = args.max_goal_spread
        if args.max_goal_angle is not None and kind != "position":
            options["max_goal_angle"] = args.max_goal_angle
    if args.no_timing:
        if kind == "position":
            raise UsageError("--no-timing applies to orientation and pose models: cdsp fit learns no time law for positions alone")
        options["timing"] = False
    if args.components is None:
        from cdsp.learn import fit
        from cdsp.learn.orientation import POSE_COMPONENTS

        default = inspect.signature(fit).parameters["n_components"].default if kind == "position" else POSE_COMPONENTS
        k_text = f"{_components_text(default)} (default)"
    else:
        k_text = _components_text(args.components)
    n_samples = sum(demo.n_samples for demo in demos)
    what = f"d = {demos[0].dim}" if kind == "position" else "poses"
    _progress(
        f"fitting {args.method} {kind} primitive (K {k_text}, seed {args.seed}) on {len(demos)} "
        f"demonstrations from {source}: {what}, {n_samples} samples ..."
    )
    tic = time.perf_counter()
    primitive = _fit(kind, demos, args.verbose, options)
    fit_s = time.perf_counter() - tic
    save(primitive, args.output)
    _print_rows(_summary(kind, primitive, demos, args.output, fit_s))
    return EXIT_OK


#: Words read as Python's constants whatever their case (True, true, TRUE; JSON knows only true).
_CONSTANTS = {"true": True, "false": False, "none": None, "null": None}


def _option(text: str) -> tuple[str, Any]:
    """``NAME=VALUE`` of ``--warp-option`` / ``--sd-option``: the value as JSON (2, 1e-3, [0.5, 1]), true / false, or a word."""
    name, sep, value = text.partition("=")
    name, value = name.strip(), value.strip()
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, e.g. refit_rate=2, got {text!r}")
    if value.lower() in _CONSTANTS:
        return name, _CONSTANTS[value.lower()]
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        return name, value  # a word, e.g. search=pursuit
    if isinstance(parsed, float) and parsed.is_integer() and "." not in value:
        parsed = int(parsed)  # 1e2: a count written in exponent notation
    return name, parsed


def _read(args: argparse.Namespace) -> tuple[list[Any], Any]:
    from cdsp.recordings import read_recordings

    return read_recordings(
        args.demo_files, kind=args.kind, align_goals=args.align_goals, max_goal_spread=args.max_goal_spread,
        move_goals=False, max_goal_angle=args.max_goal_angle, **reading_keywords(args),
    )


def _fit(kind: str, demos: list[Any], verbose: bool, options: dict[str, Any]) -> Any:
    # Goals were checked by the readers; the fits align them (options["align_goals"]) and record the spread.
    options = {**options, "progress": _progress}  # one stderr line per stage: a long fit shows progress
    if kind == "position":
        from cdsp.learn import fit

        return fit(demos, verbose=verbose, **options)
    if kind == "orientation":
        from cdsp.learn.orientation import fit_orientation

        return fit_orientation(demos, verbose=verbose, **options)
    from cdsp.learn.pose import fit_pose

    return fit_pose(demos, verbose=verbose, **options)


def _summary(kind: str, primitive: Any, demos: list[Any], output: Path, fit_s: float) -> list[tuple[str, Any]]:
    import numpy as np

    from cdsp.metrics import velocity_rmse

    info = dict(getattr(primitive, "info", {}) or {})
    if kind == "position":
        parts = {"": primitive}
        what = f"{primitive.kind}, d = {primitive.dim}"
    elif kind == "orientation":
        parts = {"": primitive.field}
        what = "orientation"
    else:
        parts = {"position ": primitive.position, "orientation ": primitive.orientation.field}
        what = "pose"
    rows: list[tuple[str, Any]] = [
        ("model", f"{output} ({what})"),
        ("method", primitive.method),
    ]
    for prefix, part in parts.items():
        part_info = dict(getattr(part, "info", {}) or {})
        rows += [
            (f"{prefix}components", part.n_components),
            (f"{prefix}gamma", _fmt(getattr(part, "gamma", None), ".4g")),
            *_solver_rows(prefix, part_info, ("solver_status", "status", "return_status")),
        ]
    rows.append(("fit time", f"{fit_s:.2f} s"))
    if kind == "position":
        x_all = np.concatenate([demo.x for demo in demos])
        xdot_all = np.concatenate([demo.xdot for demo in demos])
        vrmse = velocity_rmse(primitive.velocity(x_all), xdot_all)
        rows.append(("train vRMSE", f"{vrmse:.4g} (data units / s)"))
    elif kind == "pose":
        positions = [demo.position_demonstration() for demo in demos]
        x_all = np.concatenate([d.x for d in positions])
        xdot_all = np.concatenate([d.xdot for d in positions])
        vrmse = velocity_rmse(primitive.position.velocity(x_all), xdot_all)
        rows.append(("train vRMSE", f"{vrmse:.4g} (position, data units / s)"))
    if kind != "position":
        timed = {"orientation": primitive} if kind == "orientation" else {"position": primitive.position,
                                                                          "orientation": primitive.orientation}
        rows += [_timing_row(f"{name} timing", part) for name, part in timed.items()]
    rows += _goal_spread_rows(info)
    if kind == "position" and primitive.kind == "position-warp":
        rows += _warp_rows("", primitive)
    for prefix, part in parts.items():
        if hasattr(part, "certified_region"):  # cdsp-sd: a pointwise certificate on a region, not LMIs
            rows += _region_rows(prefix, part)
        else:
            rows.append((f"{prefix}lmi_max_eig", _certificate(_certified_margin(part), part.method)))
    return rows


def read_demonstration_file(path: str | os.PathLike) -> Any:
    """Read one position demonstration from a .csv, .npy or .npz file (see ``cdsp fit --help``).

    A thin wrapper over :mod:`cdsp.recordings` with no preprocessing beyond the timestamp
    checks.

    Args:
        path: File holding an array of shape (n, 1 + d), columns t, x1..xd (or a CSV whose
            header names the columns); a .npz may instead hold arrays ``t`` (n,) and ``x`` (n, d).

    Returns:
        The :class:`cdsp.data.demonstration.Demonstration`, velocities from the positions,
        labelled with the file name.

    Raises:
        RecordingError: (a :class:`~cdsp.exceptions.DemonstrationError`) missing or
            unreadable file, unknown extension, or an array of the wrong shape (the message
            says what was expected and what came).
    """
    from cdsp.exceptions import RecordingError
    from cdsp.recordings import load_recordings, preprocess

    path = Path(path)
    recordings = load_recordings(path)
    if len(recordings) != 1:
        raise RecordingError(f"{path}: expected one demonstration, got a stack of {len(recordings)}", path=path)
    demo, _ = preprocess(recordings[0], kind="position")
    return demo
