"""``cdsp rollout``: run a saved primitive from a start position."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cdsp._argument_types import positive_float, positive_int, vector
from cdsp.cli._common import (
    EXIT_OK,
    _print_rows,
    _progress,
    _training_dt,
    _vec,
    check_destination,
)
from cdsp.exceptions import UsageError

if TYPE_CHECKING:
    import numpy as np

_DEFAULT_DT = 0.01  # [s] rollout step when neither --dt nor the model says otherwise


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
    rollout = commands.add_parser(
        "rollout",
        help="run a saved primitive from a start position",
        description="Integrate a saved primitive with explicit Euler from a start position. A --dt "
        "beyond the field's explicit-Euler step limit is split into equal sub-steps (the CSV keeps "
        "--dt); one more than 10000 times the limit is refused. A certified model whose rollout "
        "diverges is an error (exit 2), never a trajectory.",
        epilog="A negative first coordinate works either way: --start -3,4 or --start=-3,4.",
    )
    rollout.add_argument("model", type=Path, help="model file written by 'cdsp fit'")
    rollout.add_argument("--start", required=True, type=vector, metavar="X1,X2[,X3]",
                         help="start position, comma-separated, in the model's units")
    rollout.add_argument("--dt", type=positive_float, default=None,
                         help="time step [s] (default: the training data's mean step if "
                         f"the model records it, else {_DEFAULT_DT})")
    length = rollout.add_mutually_exclusive_group()
    length.add_argument("--steps", type=positive_int, metavar="N",
                        help="number of Euler steps")
    length.add_argument("--until-converged", action="store_true",
                        help="run until within the tolerance of the goal (the default)")
    rollout.add_argument("--tol", type=positive_float, default=None,
                         help="convergence tolerance, model units (default: rollout's)")
    rollout.add_argument("--max-steps", type=positive_int, default=None, metavar="N",
                         help="step limit with --until-converged (default: rollout's)")
    rollout.add_argument("-o", "--output", type=Path, metavar="CSV",
                         help="write the trajectory as CSV with columns t,x1..xd")
    rollout.add_argument("--compiled", action="store_true",
                         help="evaluate the field with its generated C code (cdsp export, built with the system C "
                         "compiler in a temporary folder); the rollout loop and its checks stay Python's")
    rollout.set_defaults(handler=_run_rollout)  # fmt: skip


def _run_rollout(args: argparse.Namespace) -> int:
    import numpy as np

    from cdsp.io import load
    from cdsp.metrics import final_distance

    if args.output is not None:
        check_destination(args.output, "-o", example="path.csv")
    primitive = load(args.model)
    if not hasattr(primitive, "dim"):
        kind = type(primitive).__name__
        raise UsageError(f"{args.model}: cdsp rollout runs position models; this is a {kind} "
                         "(use cdsp play for a pose model, or the Python API's rollout)")  # fmt: skip
    x0 = args.start
    if x0.shape != (primitive.dim,):
        raise UsageError(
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
    from cdsp.certificates.euler import MAX_SUBSTEPS
    from cdsp.exceptions import ParameterError

    try:
        n_sub = primitive.substeps(dt)
    except ParameterError:
        limit = primitive.euler_dt_limit
        raise UsageError(f"--dt: a step of {dt:g} s{dt_source} is {dt / limit:.3g} times this model's explicit-Euler "
                         f"step limit {limit:.3g} s (more than {MAX_SUBSTEPS} sub-steps per step); pass --dt "
                         f"{MAX_SUBSTEPS * limit:.3g} or smaller") from None  # fmt: skip
    if args.compiled:
        primitive = _compiled(primitive)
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
        ("steps", f"{x.shape[0] - 1} of dt {dt:g} s{dt_source}"
                  + ("" if n_sub == 1 else f", each {n_sub} Euler sub-steps (the field's step limit is "
                                           f"{primitive.euler_dt_limit:.3g} s)")),
        ("duration", f"{t[-1] - t[0]:.4g} s"),
        ("start", _vec(x[0])),
        ("end", _vec(x[-1])),
        ("goal", _vec(np.asarray(primitive.goal))),
        ("final distance", f"{distance:.4g} (model units)"),
        ("converged", "yes" if result.converged else "no"),
    ]
    if args.compiled:
        rows.append(("field", "evaluated by the compiled C library (CasADi-generated, cdsp export)"))
    if args.output is not None:
        rows.append(("trajectory", str(args.output)))
    _print_rows(rows)
    return EXIT_OK


def _compiled(primitive: Any) -> Any:
    """``--compiled``: the same primitive with its field evaluated by the generated C code."""
    import time

    from cdsp.export import compile_primitive, compiled_primitive

    tic = time.perf_counter()
    library = compile_primitive(primitive, name="rolled_out")  # no compiler, an uncertified model: one-line errors
    _progress(f"compiled the field to C ({', '.join(library.functions)}) in {time.perf_counter() - tic:.1f} s")
    compiled = compiled_primitive(library, primitive)
    compiled._library = library  # the library's temporary folder lives as long as the primitive
    return compiled


def _write_csv_atomic(path: Path, t: np.ndarray, x: np.ndarray) -> None:
    import numpy as np

    from cdsp.io import replacing

    header = ",".join(["t"] + [f"x{i + 1}" for i in range(x.shape[1])])
    with replacing(path) as tmp, open(tmp, "w", encoding="utf-8") as handle:
        np.savetxt(handle, np.column_stack([t, x]), delimiter=",", header=header, comments="", fmt="%.17g")
