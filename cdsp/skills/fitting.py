"""Fit one skill and score it: the task a library fit sends to a worker, and the record it returns.

A record holds the model (as plain JSON values: the calling process rebuilds the primitive from
them, which checks its certificate again, and writes the model file), the certificate in brief, the fit error
(velocity RMSE on the training samples), the reproduction error from every demonstration's
start (DTW distance and swept error area, time-aligned, over the demonstration's duration; for
orientations the mean angle) and whether each reproduction ends at the goal after
:data:`HORIZON` times the demonstration's duration. A fit that fails gives a record with its
error instead: one broken skill never stops a library.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from cdsp.exceptions import CdspError
from cdsp.skills.skill import Skill

#: Reproductions are judged after this many times each demonstration's duration (the benchmarks' horizon).
HORIZON = 5

#: A reproduction has converged within this distance of the goal [data units] / angle [rad].
POSITION_TOL = 0.1
ANGLE_TOL = 0.01


def fit_primitive(kind: str, demos: Sequence[Any], options: Mapping[str, Any]) -> Any:
    """Fit a primitive of ``kind`` with the keyword arguments ``options`` (those of :func:`cdsp.fit`)."""
    if kind == "position":
        from cdsp.learn import fit

        return fit(list(demos), **options)
    if kind == "orientation":
        from cdsp.learn.orientation import fit_orientation

        return fit_orientation(list(demos), **options)
    from cdsp.learn.pose import fit_pose

    return fit_pose(list(demos), **options)


def fit_skill(skill: Skill, options: Mapping[str, Any]) -> dict[str, Any]:
    """Fit ``skill`` with ``options`` (method, n_components, gamma, seed, ...) and score it.

    Returns:
        The skill's record: ``name``, ``kind``, ``source``, ``options``, ``n_demos``, and either
        ``status: "ok"`` with ``model`` (the model file's document), ``certificate``,
        ``fit_error``, ``reproduction_error``, ``converged``, ``final_max``, ``fit_s``, or
        ``status: "failed"`` with ``error``.
    """
    from cdsp.io import to_jsonable

    options = {**skill.fit_options, **options}
    record: dict[str, Any] = {"name": skill.name, "kind": skill.kind, "source": skill.source,
                              "options": to_jsonable(dict(options)), "n_demos": len(skill.demos),
                              "n_samples": skill.n_samples, "data_sha256": skill.digest()}  # fmt: skip
    tic = time.perf_counter()
    try:
        primitive = fit_primitive(skill.kind, skill.demos, options)
    except CdspError as exc:  # the fit's own errors (solver failure, bad data): recorded, the others go on
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}", fit_s=time.perf_counter() - tic)
        return record
    record["fit_s"] = time.perf_counter() - tic
    record.update(status="ok", method=primitive.method, fitted=fitted_parameters(skill.kind, primitive),
                  model=model_document(primitive),
                  certificate=certificate_summary(primitive), **score(skill.kind, primitive, skill.demos))  # fmt: skip
    return record


def fitted_parameters(kind: str, primitive: Any) -> dict[str, Any]:
    """K and gamma of the fitted model (of its position part for a pose; ``None`` where a kind has none)."""
    part = primitive.position if kind == "pose" else primitive.field if kind == "orientation" else primitive
    k, gamma = getattr(part, "n_components", None), getattr(part, "gamma", None)
    return {"n_components": None if k is None else int(k), "gamma": None if gamma is None else float(gamma)}


def model_document(primitive: Any) -> dict[str, Any]:
    """``{"kind", "model"}`` of ``primitive`` (:func:`cdsp.io.nested_to_dict`), plain JSON values only."""
    import json

    from cdsp.io import nested_to_dict, to_jsonable

    return json.loads(json.dumps(to_jsonable(nested_to_dict(primitive))))


def certificate_summary(primitive: Any) -> dict[str, Any]:
    """What the model guarantees, in brief: certified or not, the certificate's type, margin and conditions."""
    certificate = getattr(primitive, "certificate", None)
    if certificate is None:
        return {"certified": False, "type": None}
    out: dict[str, Any] = {"certified": True, "type": type(certificate).__name__}
    margin = getattr(certificate, "margin", None)
    if isinstance(margin, (int, float)) and np.isfinite(margin):
        out["margin"] = float(margin)
    region = getattr(primitive, "certified_region", None)
    if region is not None and hasattr(region, "to_dict"):
        out["region"] = region.to_dict()
    return out


def score(kind: str, primitive: Any, demos: Sequence[Any]) -> dict[str, Any]:
    """Fit error and reproduction error of ``primitive`` on ``demos`` (see the module's docstring)."""
    if kind == "position":
        from cdsp.bench.evaluation import evaluate_primitive
        from cdsp.metrics import velocity_rmse

        evaluation = evaluate_primitive(primitive, list(demos), horizon=HORIZON, tol=POSITION_TOL)
        x = np.concatenate([demo.x for demo in demos])
        xdot = np.concatenate([demo.xdot for demo in demos])
        return {
            "fit_error": {"vrmse": velocity_rmse(primitive.velocity(x), xdot)},
            "reproduction_error": {"dtwd": evaluation.dtwd, "sea": evaluation.sea},
            "converged": evaluation.converged,
            "final_max": {"position": evaluation.final_dist_max},
        }
    return _score_rotations(kind, primitive, demos)


def _score_rotations(kind: str, primitive: Any, demos: Sequence[Any]) -> dict[str, Any]:
    from cdsp.metrics import dtw_distance, swept_error_area, velocity_rmse
    from cdsp.spaces import quaternion as quat

    errors: dict[str, list[float]] = {"ori_err": [], "dtwd": [], "sea": []}
    finals: dict[str, list[float]] = {"position": [], "orientation": []}
    for demo in demos:
        n = demo.n_samples
        steps = HORIZON * n - 1
        if kind == "pose":
            moved = primitive.with_goal(demo.goal_position, demo.goal_quaternion)
            run = moved.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt, n_steps=steps,
                                duration=demo.duration)  # fmt: skip
            position = np.asarray(run.position)
            errors["dtwd"].append(dtw_distance(demo.position, position[:n]))
            errors["sea"].append(swept_error_area(demo.position, position[:n]))
            finals["position"].append(float(np.linalg.norm(position[-1] - demo.goal_position)))
        else:
            moved = primitive.with_goal(demo.goal_quaternion)
            run = moved.rollout(demo.start_quaternion, demo.mean_dt, n_steps=steps, duration=demo.duration)
        quaternion = np.asarray(run.quaternion if kind == "pose" else run.q)
        errors["ori_err"].append(float(np.mean(quat.distance(quaternion[:n], demo.quaternion))))
        finals["orientation"].append(float(quat.distance(quaternion[-1], demo.goal_quaternion)))
    reproduction = {key: float(np.mean(values)) for key, values in errors.items() if values}
    final = {key: float(max(values)) for key, values in finals.items() if values}
    converged = final["orientation"] < ANGLE_TOL and final.get("position", 0.0) < POSITION_TOL
    out: dict[str, Any] = {"reproduction_error": reproduction, "converged": bool(converged), "final_max": final}
    if kind == "pose":
        positions = [demo.position_demonstration() for demo in demos]
        x = np.concatenate([d.x for d in positions])
        xdot = np.concatenate([d.xdot for d in positions])
        out["fit_error"] = {"vrmse": velocity_rmse(primitive.position.velocity(x), xdot)}
    else:
        out["fit_error"] = {}
    return out
