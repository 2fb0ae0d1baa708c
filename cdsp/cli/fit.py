"""``cdsp fit``: learn a primitive from demonstration files or a LASA motion and save it."""

from __future__ import annotations

import argparse
import inspect
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import DemonstrationError

from cdsp.cli._common import (
    EXIT_OK,
    UsageError,
    _METHODS,
    _certificate,
    _components,
    _components_text,
    _first,
    _fmt,
    _lmi_max_eig,
    _positive_float,
    _print_rows,
    _progress,
)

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


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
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
        raise UsageError("give demonstration files or --lasa SHAPE, not both")
    if not args.lasa and not args.demo_files:
        raise UsageError("expected demonstration files or --lasa SHAPE, got neither")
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
    return EXIT_OK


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
