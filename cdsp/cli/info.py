"""``cdsp info MODEL``: what a model file holds: kind, certificate, training data, how it was fitted."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from cdsp.cli._common import (
    EXIT_OK,
    _certified_margin,
    _fmt,
    _goal_spread_rows,
    _print_rows,
    _region_rows,
    _solver_rows,
    _timing_row,
    _vec,
    _warp_rows,
)
from cdsp.methods import CERTIFIED


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
    info = commands.add_parser(
        "info",
        help="describe a saved model: kind, certificate, training data",
        description="Load a model file (its certificate is re-checked on load) and describe "
        "what was learned, its contraction certificate and its training data.",
    )
    info.add_argument("model", type=Path, help="model file written by 'cdsp fit'")
    info.add_argument("--json", action="store_true",
                      help="print the file's header and the models' info as JSON instead")
    info.set_defaults(handler=_run_info)  # fmt: skip


def _run_info(args: argparse.Namespace) -> int:
    from cdsp.io import load, registered_kinds

    primitive = load(args.model)  # validates the file and re-checks the certificate
    header = json.loads(args.model.read_text(encoding="utf-8"))
    kind = next((k for k, cls in registered_kinds().items() if type(primitive) is cls), header.get("kind", "?"))
    if args.json:
        from cdsp.io import strict_jsonable

        document = {
            "kind": kind, "format_version": header.get("version"), "cdsp_version": header.get("cdsp_version"),
            "certified": bool(getattr(primitive, "certified", False)), "lmi_max_eig": _certified_margin(primitive),
            "info": getattr(primitive, "info", {}),
        }
        if kind == "pose":
            document["position_info"] = primitive.position.info
            document["orientation_info"] = primitive.orientation.info
        elif kind == "orientation":
            document["field_info"] = primitive.field.info
        print(json.dumps(strict_jsonable(document), indent=2))
        return EXIT_OK
    rows: list[tuple[str, Any]] = [
        ("model", f"{args.model} (format version {header.get('version')}, written by cdsp {header.get('cdsp_version', '?')})"),
        ("kind", kind),
    ]
    if kind == "position":
        rows += _position_rows("", primitive, "data units") + _goal_spread_rows(primitive.info)
        if primitive.time_law is not None:
            rows.append(_timing_row("timing", primitive))
    elif kind == "position-sd":
        rows += _position_rows("", primitive, "data units") + _goal_spread_rows(primitive.info)
        rows.append(("metric M(x)", f"{len(primitive.metrics)} SPD matrices mixed by smooth weights"))
        rows += _region_rows("", primitive)
    elif kind == "position-warp":
        rows += _position_rows("", primitive, "data units") + _goal_spread_rows(primitive.info) + _warp_rows("", primitive)
    elif kind == "orientation":
        rows.append(("goal quaternion", f"{_vec(primitive.goal)} (w, x, y, z)"))
        rows += _goal_spread_rows(primitive.info) + [_timing_row("orientation timing", primitive)]
        rows += _position_rows("", primitive.field, "rad")
    elif kind == "pose":
        rows += [
            ("goal position", _vec(primitive.goal_position)),
            ("goal quaternion", f"{_vec(primitive.goal_quaternion)} (w, x, y, z)"),
        ]
        rows += _training_rows("", primitive.info)
        rows += _position_rows("position ", primitive.position, "data units", training=False)
        rows += _goal_spread_rows(primitive.info)
        rows += [_timing_row("orientation timing", primitive.orientation), _timing_row("position timing", primitive.position)]
        rows += _position_rows("orientation ", primitive.orientation.field, "rad", training=False)
        rows.append(("certificate", _certificate_text(primitive) + " (the worse of the two parts)"))
    else:
        rows.append(("model", repr(primitive)))
    _print_rows(rows)
    return EXIT_OK


def _position_rows(prefix: str, primitive: Any, unit: str, *, training: bool = True) -> list[tuple[str, Any]]:
    info = dict(getattr(primitive, "info", {}) or {})
    rows: list[tuple[str, Any]] = [
        (f"{prefix}method", primitive.method),
        (f"{prefix}dimension", primitive.dim),
        (f"{prefix}components", primitive.n_components),
    ]
    if prefix != "orientation " and getattr(primitive, "goal", None) is not None and unit != "rad":
        rows.append((f"{prefix}goal", f"{_vec(primitive.goal)} ({unit})"))
    rate = getattr(primitive, "rate", None)
    rows.append((f"{prefix}gamma", _fmt(getattr(primitive, "gamma", None), ".4g")
                 + ("" if rate is None else f" (guaranteed rate {rate:.4g} 1/s)")))
    metric = getattr(primitive, "metric", None)
    if metric is not None:
        import numpy as np

        eig = np.linalg.eigvalsh(np.asarray(metric))
        rows.append((f"{prefix}metric M", f"eigenvalues {_vec(eig)}, cond {eig[-1] / eig[0]:.4g}"))
    rows.append((f"{prefix}lmi_max_eig", _certificate_text(primitive)))
    rows += _solver_rows(prefix, info)
    if info.get("fit_s") is not None:
        rows.append((f"{prefix}fit time", f"{info['fit_s']:.2f} s"))
    hyper = info.get("hyper_parameters")
    if hyper:
        rows.append((f"{prefix}hyper-parameters", ", ".join(f"{k}={v}" for k, v in hyper.items())))
    if training:
        rows += _training_rows(prefix, info, primitive)
    rows.append((f"{prefix}scales", f"L {primitive.length_scale:.4g} ({unit}), T {primitive.time_scale:.4g} s"))
    return rows


def _certificate_text(primitive: Any) -> str:
    """The certificate's verdict: "holds" only when the whole check of cdsp.certificates.checker passed on load."""
    eig = _certified_margin(primitive)
    value = "n/a" if eig is None else f"{eig:.3e}"
    if getattr(primitive, "certified", False) is True and eig is not None and eig < 0:
        return f"{value} (< 0: contraction certificate holds; every condition re-checked on load, docs/certificate.md)"
    if primitive.method not in CERTIFIED:
        return f"{value} ({primitive.method} carries no contraction certificate)"
    return f"{value} (NOT certified)"


def _training_rows(prefix: str, info: dict[str, Any], primitive: Any = None) -> list[tuple[str, Any]]:
    n_demos, n_samples, mean_dt = info.get("n_demonstrations"), info.get("n_samples"), info.get("mean_dt")
    if n_demos is None and n_samples is None:
        return [(f"{prefix}training data", "not recorded in the model")]
    text = f"{n_demos} demonstration(s), {n_samples} samples"
    if mean_dt is not None:
        text += f", mean step {mean_dt:.4g} s"
    duration = getattr(primitive, "time_scale", None)
    if duration is not None:
        text += f", mean duration {duration:.4g} s"
    if info.get("aligned_goals"):
        text += ", goals aligned"
    return [(f"{prefix}training data", text)]

