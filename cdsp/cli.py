"""The ``cdsp`` command line: fit a primitive, roll it out, run the LASA benchmark.

Examples::

    cdsp fit --lasa Angle -o angle.json
    cdsp fit demo1.csv demo2.csv demo3.csv -o reach.json --components 4
    cdsp rollout angle.json --start=-180,10 -o path.csv
    cdsp bench lasa --shapes Angle,Sine --out results/lasa

Exit codes: 0 on success, 2 on a usage error or a cdsp error (bad demonstrations, a
failed fit, an unreadable model file, ...), which is reported on stderr as one line,
without a traceback; 130 when interrupted.
"""

from __future__ import annotations

import argparse
import inspect
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import CdspError, DemonstrationError

_EXIT_OK = 0
_EXIT_ERROR = 2
_EXIT_INTERRUPTED = 130

_METHODS = ("cdsp", "seds", "gmr")
_DEFAULT_DT = 0.01  # [s] rollout step when neither --dt nor the model says otherwise

# Options whose value may start with "-" (a negative coordinate), e.g. "--start -3,4".
_VECTOR_OPTIONS = ("--start",)

_DEMO_FILES_HELP = """\
demonstration files:
  One file per demonstration, an array of shape (n, 1 + d), d = 2 or 3: column 0 is
  time t [s] (strictly increasing), columns 1..d are the positions x1..xd (any unit,
  e.g. mm or m; the model uses the same unit). Velocities are computed from the
  positions; every demonstration must end at the same goal (or pass --align-goals).
    .csv  comma-separated numbers, one sample per line; one header line is allowed
    .npy  a single array saved with numpy.save
    .npz  either arrays "t" (n,) and "x" (n, d), or one array of shape (n, 1 + d)
"""


class _UsageError(Exception):
    """A command-line value that is well-formed but does not fit (reported, exit 2)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``cdsp`` command line.

    Args:
        argv: Arguments without the program name; defaults to ``sys.argv[1:]``.

    Returns:
        The process exit code: 0 on success, 2 on a usage or cdsp error, 130 when
        interrupted.
    """
    parser = build_parser()
    arguments = _join_vector_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = parser.parse_args(arguments)
    except SystemExit as exc:  # argparse has printed usage and message (or --help)
        return exc.code if isinstance(exc.code, int) else _EXIT_ERROR
    try:
        return args.handler(args)
    except _UsageError as exc:
        print(f"cdsp {args.command}: error: {exc}", file=sys.stderr)
        return _EXIT_ERROR
    except CdspError as exc:
        print(f"cdsp {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return _EXIT_ERROR
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"cdsp {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return _EXIT_ERROR
    except KeyboardInterrupt:
        print(f"cdsp {args.command}: interrupted", file=sys.stderr)
        return _EXIT_INTERRUPTED


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of the ``cdsp`` command (subcommands fit, rollout, bench)."""
    parser = argparse.ArgumentParser(
        prog="cdsp",
        description="Learn contracting dynamical-system movement primitives (CDSP) from "
        "demonstrations, roll them out, and benchmark them on LASA.",
    )
    parser.add_argument("--version", action="version", version=f"cdsp {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_fit(commands)
    _add_rollout(commands)
    _add_bench(commands)
    return parser


# --------------------------------------------------------------------------- fit


def _add_fit(commands: Any) -> None:
    fit = commands.add_parser(
        "fit",
        help="learn a primitive from demonstrations and save it",
        description="Learn a position primitive from demonstrations and save it to a "
        "versioned JSON model file (written atomically).",
        epilog=_DEMO_FILES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    fit.add_argument("demo_files", nargs="*", metavar="DEMO_FILE", type=Path,
                     help="demonstration files (.csv, .npy, .npz), one per demonstration")
    fit.add_argument("--lasa", metavar="SHAPE",
                     help="use the 7 demonstrations of a bundled LASA motion instead of files")
    fit.add_argument("-o", "--output", required=True, type=Path, metavar="MODEL",
                     help="model file to write, e.g. model.json")
    fit.add_argument("--method", choices=_METHODS, default="cdsp",
                     help="cdsp: learned contraction metric (default); seds: metric fixed to "
                     "the identity; gmr: unconstrained regression, no convergence guarantee")
    fit.add_argument("--components", type=_components, default=None, metavar="K|K1,K2|auto",
                     help="number of Gaussian components K; candidates K1,K2,... (the best "
                     "reproduction is kept); or 'auto' to choose K by BIC (default: "
                     "cdsp.fit's default)")
    fit.add_argument("--gamma", type=_positive_float, default=None, metavar="G",
                     help="contraction rate (default: fit's default)")
    fit.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    fit.add_argument("--align-goals", action="store_true",
                     help="translate demonstrations that end at different goals onto their "
                     "mean goal instead of refusing them")
    fit.add_argument("-v", "--verbose", action="store_true", help="show the solver's output")
    fit.set_defaults(handler=_run_fit)  # fmt: skip


def _run_fit(args: argparse.Namespace) -> int:
    from cdsp.demonstration import check_common_goal
    from cdsp.io import save
    from cdsp.learn import fit
    from cdsp.metrics import velocity_rmse

    if args.lasa and args.demo_files:
        raise _UsageError("give demonstration files or --lasa SHAPE, not both")
    if not args.lasa and not args.demo_files:
        raise _UsageError("expected demonstration files or --lasa SHAPE, got neither")
    if args.lasa:
        from cdsp.bench.lasa import resolve_shapes
        from cdsp.datasets.lasa import load_lasa

        shape = resolve_shapes([args.lasa])[0]
        demos = load_lasa(shape)
        source = f"LASA {shape}"
    else:
        demos = [read_demonstration_file(path) for path in args.demo_files]
        source = f"{len(demos)} file(s)"
    demos = check_common_goal(demos, align=args.align_goals)
    n_samples = sum(demo.n_samples for demo in demos)
    components = args.components
    if components is None:
        default = inspect.signature(fit).parameters["n_components"].default
        components = f"{_components_text(default)} (default)"
    else:
        components = _components_text(components)
    _progress(
        f"fitting {args.method} (K {components}, seed {args.seed}) on {len(demos)} "
        f"demonstrations from {source}: d = {demos[0].dim}, {n_samples} samples ..."
    )
    options: dict[str, Any] = {"seed": args.seed}
    if args.components is not None:
        options["n_components"] = args.components
    if args.gamma is not None:
        options["gamma"] = args.gamma
    tic = time.perf_counter()
    primitive = fit(demos, method=args.method, verbose=args.verbose, **options)
    fit_s = time.perf_counter() - tic
    save(primitive, args.output)
    info = dict(getattr(primitive, "info", {}) or {})
    x_all = np.concatenate([demo.x for demo in demos])
    xdot_all = np.concatenate([demo.xdot for demo in demos])
    vrmse = velocity_rmse(primitive.velocity(x_all), xdot_all)
    eig = _lmi_max_eig(primitive)
    status = _first(info, "solver_status", "status", "return_status") or "-"
    iterations = _first(info, "iterations", "iter_count", "n_iterations")
    rows = [
        ("model", f"{args.output} (position, d = {primitive.dim})"),
        ("method", primitive.method),
        ("components", primitive.n_components),
        ("gamma", _fmt(getattr(primitive, "gamma", None), ".4g")),
        ("fit time", f"{fit_s:.2f} s"),
        ("solver", status if iterations is None else f"{status}, {iterations} iterations"),
        ("train vRMSE", f"{vrmse:.4g} (data units / s)"),
        ("lmi_max_eig", _certificate(eig, primitive.method)),
    ]
    _print_rows(rows)
    return _EXIT_OK


def read_demonstration_file(path: str | os.PathLike) -> Any:
    """Read one demonstration from a .csv, .npy or .npz file (see ``cdsp fit --help``).

    Args:
        path: File holding an array of shape (n, 1 + d), columns t, x1..xd; a .npz may
            instead hold arrays ``t`` (n,) and ``x`` (n, d).

    Returns:
        The :class:`cdsp.demonstration.Demonstration`, velocities from the positions,
        labelled with the file name.

    Raises:
        DemonstrationError: Missing or unreadable file, unknown extension, or an array
            of the wrong shape (the message says what was expected and what came).
    """
    from cdsp.demonstration import Demonstration

    path = Path(path)
    if not path.is_file():
        raise DemonstrationError(f"{path}: no such demonstration file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            table = _read_csv(path)
        elif suffix == ".npy":
            table = np.load(path, allow_pickle=False)
        elif suffix == ".npz":
            with np.load(path, allow_pickle=False) as archive:
                if {"t", "x"} <= set(archive.files):
                    t, x = archive["t"], archive["x"]
                    return Demonstration.from_positions(t, x, label=path.name)
                if len(archive.files) != 1:
                    raise DemonstrationError(
                        f"{path}: expected arrays 't' and 'x', or a single array, "
                        f"got {sorted(archive.files)}"
                    )
                table = archive[archive.files[0]]
        else:
            raise DemonstrationError(
                f"{path}: expected a .csv, .npy or .npz demonstration file, got '{suffix}'"
            )
    except (ValueError, OSError, EOFError) as exc:
        if isinstance(exc, DemonstrationError):
            raise
        raise DemonstrationError(f"{path}: cannot read the demonstration: {exc}") from exc
    table = np.asarray(table)
    if table.ndim != 2 or table.shape[1] not in (3, 4):
        raise DemonstrationError(
            f"{path}: expected an array of shape (n, 3) or (n, 4) (columns t, x1..xd), "
            f"got {table.shape}"
        )
    if table.dtype.kind not in "biuf":
        raise DemonstrationError(f"{path}: expected numbers, got dtype {table.dtype}")
    return Demonstration.from_positions(table[:, 0], table[:, 1:], label=path.name)


def _read_csv(path: Path) -> np.ndarray:
    try:
        return np.loadtxt(path, delimiter=",", ndmin=2)
    except ValueError:
        return np.loadtxt(path, delimiter=",", ndmin=2, skiprows=1)  # one header line


# --------------------------------------------------------------------------- rollout


def _add_rollout(commands: Any) -> None:
    rollout = commands.add_parser(
        "rollout",
        help="run a saved primitive from a start position",
        description="Integrate a saved primitive with explicit Euler from a start position.",
        epilog="A negative first coordinate works either way: --start -3,4 or --start=-3,4.",
    )
    rollout.add_argument("model", type=Path, help="model file written by 'cdsp fit'")
    rollout.add_argument("--start", required=True, type=_vector, metavar="X1,X2[,X3]",
                         help="start position, comma-separated, in the model's units")
    rollout.add_argument("--dt", type=_positive_float, default=None,
                         help="time step [s] (default: the training data's mean step if "
                         f"the model records it, else {_DEFAULT_DT})")
    length = rollout.add_mutually_exclusive_group()
    length.add_argument("--steps", type=_positive_int, metavar="N",
                        help="number of Euler steps")
    length.add_argument("--until-converged", action="store_true",
                        help="run until within the tolerance of the goal (the default)")
    rollout.add_argument("--tol", type=_positive_float, default=None,
                         help="convergence tolerance, model units (default: rollout's)")
    rollout.add_argument("--max-steps", type=_positive_int, default=None, metavar="N",
                         help="step limit with --until-converged (default: rollout's)")
    rollout.add_argument("-o", "--output", type=Path, metavar="CSV",
                         help="write the trajectory as CSV with columns t,x1..xd")
    rollout.set_defaults(handler=_run_rollout)  # fmt: skip


def _run_rollout(args: argparse.Namespace) -> int:
    from cdsp.io import load
    from cdsp.metrics import final_distance

    primitive = load(args.model)
    x0 = args.start
    if x0.shape != (primitive.dim,):
        raise _UsageError(
            f"--start: expected {primitive.dim} coordinates for this {primitive.dim}-D model, "
            f"got {x0.size}"
        )
    info = dict(getattr(primitive, "info", {}) or {})
    dt, dt_source = args.dt, ""
    if dt is None:
        dt, dt_source = _training_dt(primitive, info), " (the training data's mean step)"
    if dt is None:
        dt, dt_source = _DEFAULT_DT, " (default)"
    dt = float(dt)
    extra: dict[str, Any] = {}
    if args.tol is not None:
        extra["tol"] = args.tol
    if args.steps is not None:
        _progress(f"rolling out {args.steps} steps of dt {dt:g} s from {_vec(x0)} ...")
        result = primitive.rollout(x0, dt, n_steps=args.steps, **extra)
    else:
        if args.max_steps is not None:
            extra["max_steps"] = args.max_steps
        _progress(f"rolling out from {_vec(x0)} with dt {dt:g} s until converged ...")
        result = primitive.rollout(x0, dt, until_converged=True, **extra)
    x = np.asarray(result.x)
    t = np.asarray(result.t)
    distance = final_distance(x[-1], primitive.goal) if np.all(np.isfinite(x[-1])) else np.inf
    if args.output is not None:
        _write_csv_atomic(args.output, t, x)
    rows = [
        ("steps", f"{x.shape[0] - 1} of dt {dt:g} s{dt_source}"),
        ("duration", f"{t[-1] - t[0]:.4g} s"),
        ("start", _vec(x[0])),
        ("end", _vec(x[-1])),
        ("goal", _vec(np.asarray(primitive.goal))),
        ("final distance", f"{distance:.4g} (model units)"),
        ("converged", "yes" if result.converged else "no"),
    ]
    if args.output is not None:
        rows.append(("trajectory", str(args.output)))
    _print_rows(rows)
    return _EXIT_OK


def _write_csv_atomic(path: Path, t: np.ndarray, x: np.ndarray) -> None:
    header = ",".join(["t"] + [f"x{i + 1}" for i in range(x.shape[1])])
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            np.savetxt(handle, np.column_stack([t, x]), delimiter=",", header=header,
                       comments="", fmt="%.17g")
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# --------------------------------------------------------------------------- bench


def _add_bench(commands: Any) -> None:
    bench = commands.add_parser(
        "bench", help="run a benchmark", description="Run a benchmark.",
    )
    suites = bench.add_subparsers(dest="suite", metavar="SUITE", required=True)
    lasa = suites.add_parser(
        "lasa",
        help="LASA handwriting benchmark",
        description="Fit each method on each LASA motion, reproduce the test demonstrations "
        "from their starts, and write DIR/results.json, DIR/grid_<method>.png and "
        "DIR/metrics.png. Protocol 'all' trains and tests on the 7 demonstrations; "
        "'holdout' trains on demonstrations 1-4 and tests on 5-7.",
    )
    lasa.add_argument("--shapes", type=_name_list, default=None, metavar="S1,S2",
                      help="comma-separated LASA motions (default: all 30)")
    lasa.add_argument("--methods", type=_method_list, default=list(_METHODS),
                      metavar="M1,M2", help="comma-separated methods from cdsp,seds,gmr "
                      "(default: all three)")
    lasa.add_argument("--protocol", choices=("all", "holdout"), default="all",
                      help="evaluation protocol (default: all)")
    lasa.add_argument("--out", type=Path, default=Path("bench_lasa"), metavar="DIR",
                      help="output folder (default: ./bench_lasa)")
    lasa.add_argument("--jobs", type=_positive_int, default=2, metavar="N",
                      help="parallel worker processes (default 2)")
    lasa.add_argument("--components", type=_components, default=None, metavar="K|K1,K2|auto",
                      help="Gaussian components, as for 'cdsp fit' (default: cdsp.fit's)")
    lasa.add_argument("--gamma", type=_positive_float, default=None, metavar="G",
                      help="contraction rate (default: fit's default)")
    lasa.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    lasa.add_argument("--no-figures", action="store_true", help="write results.json only")
    lasa.add_argument("-q", "--quiet", action="store_true",
                      help="no progress bar or per-task lines")
    bench.set_defaults(handler=_run_bench)  # fmt: skip


def _run_bench(args: argparse.Namespace) -> int:
    from cdsp.bench.lasa import format_table, run_lasa_benchmark

    options: dict[str, Any] = {"seed": args.seed}
    if args.components is not None:
        options["n_components"] = args.components
    if args.gamma is not None:
        options["gamma"] = args.gamma
    document = run_lasa_benchmark(
        args.shapes,
        args.methods,
        protocol=args.protocol,
        out_dir=args.out,
        jobs=args.jobs,
        fit_options=options,
        figures=not args.no_figures,
        progress=not args.quiet,
    )
    n_shapes = len(document["config"]["shapes"])
    print(
        f"LASA protocol {args.protocol}, {n_shapes} motion(s), "
        f"{len(args.methods)} method(s), {document['wall_s']:.1f} s"
    )
    print(format_table(document))
    written = ["results.json"]
    if not args.no_figures:
        written += [f"grid_{method}.png" for method in args.methods] + ["metrics.png"]
    print(f"wrote {', '.join(str(args.out / name) for name in written)}")
    return _EXIT_OK


# --------------------------------------------------------------------------- helpers


def _components(text: str) -> int | str | tuple[int, ...]:
    """K, candidates "K1,K2,..." (fit keeps the best), or 'auto' -> "bic" (K by BIC)."""
    if text.strip().lower() in ("auto", "bic"):
        return "bic"
    if "," in text:
        candidates = tuple(_positive_int(part) for part in text.split(",") if part.strip())
        if not candidates:
            raise argparse.ArgumentTypeError(f"expected K, K1,K2,... or auto, got {text!r}")
        return candidates
    return _positive_int(text)


def _components_text(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return "best of " + ",".join(str(k) for k in value)
    return str(value)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _vector(text: str) -> np.ndarray:
    parts = [part for part in text.replace(" ", "").split(",") if part]
    try:
        values = np.array([float(part) for part in parts])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers like 1.5,-2, got {text!r}"
        ) from None
    if values.size not in (2, 3) or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected 2 or 3 finite numbers, got {text!r}")
    return values


def _name_list(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated names, got {text!r}")
    return names


def _method_list(text: str) -> list[str]:
    methods = _name_list(text.lower())
    unknown = [method for method in methods if method not in _METHODS]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"expected methods from {','.join(_METHODS)}, got {','.join(unknown)}"
        )
    return list(dict.fromkeys(methods))


def _join_vector_values(argv: list[str]) -> list[str]:
    """Turn ``--start -3,4`` into ``--start=-3,4`` (argparse would read -3,4 as an option)."""
    joined: list[str] = []
    i = 0
    while i < len(argv):
        token = argv[i]
        if token in _VECTOR_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-"):
            joined.append(f"{token}={argv[i + 1]}")
            i += 2
            continue
        joined.append(token)
        i += 1
    return joined


def _training_dt(primitive: Any, info: dict[str, Any]) -> float | None:
    """Mean sampling step of the training data, if the model records enough to know it."""
    dt = _first(info, "mean_dt", "dt")
    if dt is not None:
        return float(dt)
    n_samples, n_demos = info.get("n_samples"), info.get("n_demonstrations")
    duration = getattr(primitive, "time_scale", None)  # the demonstrations' mean duration [s]
    if not (n_samples and n_demos and duration) or n_samples / n_demos <= 1:
        return None
    return float(duration) / (n_samples / n_demos - 1)


def _certificate(eig: float | None, method: str) -> str:
    if eig is None:
        return f"n/a ({method} carries no contraction certificate)"
    verdict = "< 0: contraction certificate holds" if eig < 0 else ">= 0: NOT certified"
    return f"{eig:.3e} ({verdict})"


def _lmi_max_eig(primitive: Any) -> float | None:
    try:
        value = primitive.lmi_max_eig()
    except (AttributeError, NotImplementedError):
        return None
    if value is None or not np.isfinite(value):
        return None
    return float(value)


def _first(info: dict[str, Any], *keys: str) -> Any:
    for key in keys:
        if info.get(key) is not None:
            return info[key]
    return None


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else f"{value:{spec}}"


def _vec(x: np.ndarray) -> str:
    return "(" + ", ".join(f"{value:.4g}" for value in np.asarray(x, dtype=float)) + ")"


def _print_rows(rows: Sequence[tuple[str, Any]]) -> None:
    width = max(len(name) for name, _ in rows)
    for name, value in rows:
        print(f"{name:<{width}}  {value}")


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _version() -> str:
    import cdsp

    return str(getattr(cdsp, "__version__", "unknown"))


if __name__ == "__main__":
    sys.exit(main())
