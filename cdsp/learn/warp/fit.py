"""Fitting ``cdsp-warp``: a plain ``cdsp`` field, a warp that straightens what it gets wrong, ``cdsp`` again in the warp.

1. The plain ``cdsp`` fit on the demonstrations (:func:`cdsp.learn.constant_metric.fit.fit_constant_metric`).
2. Matching targets (:class:`~cdsp.learn.options.WarpOptions`): ``"reproduction"`` maps every
   demonstration onto that field's reproduction from its start; a field that reproduces the
   warped demonstrations as well as the plain one reproduced the raw ones then retraces the
   demonstrations themselves. ``"lines"`` maps them onto straight lines to the goal.
3. The warp ``phi`` by greedy matching (:mod:`cdsp.learn.warp.matching`), every step a diffeomorphism.
4. The demonstrations in the warped coordinates (positions through ``phi``, velocities through its
   Jacobian) and a ``cdsp`` fit on them: the latent field.
5. With ``keep_plain`` the plain field (an empty warp) competes: the model whose reproductions of
   the training demonstrations (in x) sweep the least error area is returned, the rule every
   ``cdsp`` fit applies to its candidates.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from cdsp.data.warp import GaussianWarp
from cdsp.exceptions import CertificateError, FitError, SolverError
from cdsp.learn.constant_metric.fit import fit_constant_metric
from cdsp.learn.options import FitOptions
from cdsp.learn.record import FitRecord
from cdsp.learn.scoring import MixtureField, baseline_velocity_mse, reproductions
from cdsp.learn.training_data import TrainingData
from cdsp.learn.warp.matching import match
from cdsp.metrics import swept_error_area
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.warped import WarpedPrimitive


def fit_warped(data: TrainingData, options: FitOptions, record: FitRecord) -> WarpedPrimitive:
    """A ``cdsp-warp`` primitive (steps 1-5 of the module docstring).

    Raises:
        SolverError, FitError, CertificateError: as the ``cdsp`` fit, for the plain field, or for the
            latent field without ``keep_plain`` (with it, the plain field is returned and
            ``info["latent_fit_error"]`` says why).
    """
    warp_options = options.warp
    cdsp_options = dataclasses.replace(options, method="cdsp", warp=None)
    record.log("cdsp-warp 1/3: the plain cdsp field")
    plain = fit_constant_metric(data, cdsp_options, _sub_record(record), learn_metric=True)
    plain_sea = _reproduction_sea(plain, data)
    source, target = _matching_points(data, plain, warp_options)
    tic = time.perf_counter()
    warp = match(source, target, warp_options)
    match_s = time.perf_counter() - tic
    record.log(f"cdsp-warp 2/3: warp of {warp.n_steps} steps matched in {match_s:.2f} s "
               f"(least invertibility margin {warp.step_margins().min(initial=1.0):.3g})")  # fmt: skip
    record.log("cdsp-warp 3/3: the latent cdsp field in the warped coordinates")
    try:
        latent = fit_constant_metric(warped_data(data, warp), cdsp_options, _sub_record(record), learn_metric=True)
    except (SolverError, FitError, CertificateError) as exc:
        if not warp_options.keep_plain:
            raise
        # the plain field is certified and competes anyway: a failed latent fit loses nothing
        record.log(f"the latent fit failed ({exc}); keeping the plain field")
        record.info["latent_fit_error"] = str(exc)
        latent = plain
        warp = GaussianWarp.identity(data.dim)
    warped = WarpedPrimitive(latent=latent, warp=warp)
    warped_sea = _reproduction_sea(warped, data) if warp.n_steps else plain_sea
    chosen = warped
    if warp_options.keep_plain and plain_sea <= warped_sea:
        chosen = WarpedPrimitive(latent=plain, warp=GaussianWarp.identity(data.dim))
    latent_info = chosen.latent.info
    record.info.update(
        selected="warped" if chosen is warped else "plain", warp_target=warp_options.target,
        warp_steps=chosen.warp.n_steps, warp_margin=float(chosen.warp.step_margins().min(initial=1.0)),
        matched_steps=warp.n_steps, match_s=match_s, reproduction_sea_scaled=min(plain_sea, warped_sea) if warp_options.keep_plain else warped_sea,
        plain_reproduction_sea_scaled=plain_sea, warped_reproduction_sea_scaled=warped_sea,
        n_components=chosen.n_components, solver_status=latent_info.get("solver_status"),
        iterations=int(plain.info.get("iterations", 0)) + int(latent.info.get("iterations", 0)),
        lmi_max_eig=chosen.certified_margin, fit_s=record.elapsed(),
    )  # fmt: skip
    record.info["hyper_parameters"] = {**record.info.get("hyper_parameters", {}), "warp": warp_options.to_dict()}
    record.log(f"selected the {record.info['selected']} field: training SEA (scaled) plain {plain_sea:.4g}, "
               f"warped {warped_sea:.4g}; fit {record.info['fit_s']:.2f} s")  # fmt: skip
    return WarpedPrimitive(latent=chosen.latent, warp=chosen.warp, info=record.info)


def _sub_record(record: FitRecord) -> FitRecord:
    """A record for one inner ``cdsp`` fit: the outer info's data entries, the same log."""
    return FitRecord({**record.info, "method": "cdsp"}, record.log, time.perf_counter())


def warped_data(data: TrainingData, warp: GaussianWarp) -> TrainingData:
    """The training data in the warped coordinates ``phi(z) - phi(0)``: positions mapped, velocities by the Jacobian."""
    origin = warp(np.zeros((1, data.dim)))[0]
    y, jac = warp.with_jacobian(data.z)
    z = y - origin
    v = np.einsum("nij,nj->ni", jac, data.v)
    paths = [warp(path) - origin for path in data.paths]
    return TrainingData(data.goal, data.length, data.duration, z, v, paths, list(data.dts), baseline_velocity_mse(z, v))


def _reproductions(model: PositionPrimitive | WarpedPrimitive, data: TrainingData) -> list[np.ndarray]:
    """The model's Euler reproductions of the training paths from their starts (scaled units), all at once.

    The field is run as candidates are scored (:func:`cdsp.learn.scoring.reproductions`), in the
    latent coordinates for a warped model, whose states are then mapped back by ``phi^-1``.
    """
    latent = model.latent if isinstance(model, WarpedPrimitive) else model
    warp = model.warp if isinstance(model, WarpedPrimitive) else GaussianWarp.identity(data.dim)
    origin = warp(np.zeros((1, data.dim)))[0]
    field = MixtureField(latent.mixture, latent.a)
    repros = reproductions(field, [warp(path) - origin for path in data.paths], data.dts)
    if repros is None:  # a certified field cannot diverge: a numerical accident, say it plainly
        raise FitError("the cdsp-warp fit is refused: a reproduction of the training demonstrations diverged")
    return [warp.inverse(r + origin) for r in repros]


def _reproduction_sea(model: PositionPrimitive | WarpedPrimitive, data: TrainingData) -> float:
    """Mean swept error area of the reproductions of the training paths (scaled units)."""
    return float(np.mean([swept_error_area(path, repro) for path, repro in zip(data.paths, _reproductions(model, data), strict=True)]))


def _matching_points(data: TrainingData, plain: PositionPrimitive, options) -> tuple[np.ndarray, np.ndarray]:
    """Source and target points of the matching: every ``sample_every``-th point of each path, and the goal onto itself."""
    every = options.sample_every
    if options.target == "reproduction":
        targets = _reproductions(plain, data)
    else:
        targets = [_line(path) for path in data.paths]
    origin = np.zeros((1, data.dim))
    source = np.concatenate([path[::every] for path in data.paths] + [origin])
    target = np.concatenate([t[::every] for t in targets] + [origin])
    return source, target


def _line(path: np.ndarray) -> np.ndarray:
    """The straight line from the path's start to the goal (0), at each point's fraction of the arc length."""
    lengths = np.linalg.norm(np.diff(path, axis=0), axis=1)
    total = float(lengths.sum())
    s = np.concatenate([[0.0], np.cumsum(lengths)]) / (total if total > 0 else 1.0)
    return path[0] * (1.0 - s)[:, None]
