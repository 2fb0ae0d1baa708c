"""Reproduce test demonstrations with a learned primitive and score the reproductions.

This is the evaluation shared by every benchmark (LASA, recorded robot tasks, ...), with
the definitions of ``docs/benchmarks.md#metrics``:

- reproduction: from each test demonstration's first sample, explicit Euler at that
  demonstration's mean dt, for as many steps as it has samples (n points including the
  start);
- SEA: :func:`cdsp.metrics.swept_error_area` of demonstration vs reproduction, mean over
  the test demonstrations;
- DTWD: :func:`cdsp.metrics.dtw_distance` (every 10th sample), mean over the test
  demonstrations;
- vRMSE: :func:`cdsp.metrics.velocity_rmse` of ``f(x_demo)`` vs ``xdot_demo`` over all
  test samples pooled;
- convergence: each reproduction is continued to 5x its length (``5 (n - 1)`` Euler
  steps); it has converged when it ends within ``tol`` (0.1 data units, i.e. 0.1 mm on
  LASA) of the model's goal.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp.data.demonstration import Demonstration
from cdsp.exceptions import ParameterError
from cdsp.metrics import dtw_distance, final_distance, swept_error_area, velocity_rmse

#: A reproduction is run to this many times its demonstration's length to test convergence.
CONVERGENCE_HORIZON = 5

#: Distance to the goal under which a long reproduction counts as converged [data units].
CONVERGENCE_TOL = 0.1


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """Scores of one primitive on a set of test demonstrations.

    Attributes:
        sea: Mean swept error area over the test demonstrations [units^2].
        vrmse: Velocity RMSE over all test samples pooled [units / s].
        dtwd: Mean DTW distance over the test demonstrations [units].
        final_dist_max: Largest distance to the goal at the end of the long reproductions
            [units]; ``inf`` if a reproduction diverged to non-finite values.
        converged: Every long reproduction ended within ``tol`` of the goal.
        sea_per_demo: SEA of each test demonstration, shape (m,).
        dtwd_per_demo: DTW distance of each test demonstration, shape (m,).
        final_dist_per_demo: Final distance of each long reproduction, shape (m,).
        reproductions: The time-aligned reproductions, one (n_i, d) array per test
            demonstration (the first n_i points of the long runs).
        rollout_s: Wall seconds spent in all long rollouts.
        rollout_steps: Total Euler steps of the long rollouts.
    """

    sea: float
    vrmse: float
    dtwd: float
    final_dist_max: float
    converged: bool
    sea_per_demo: np.ndarray
    dtwd_per_demo: np.ndarray
    final_dist_per_demo: np.ndarray
    reproductions: tuple[np.ndarray, ...]
    rollout_s: float
    rollout_steps: int

    def metrics(self) -> dict[str, Any]:
        """Return the scalar scores and per-demonstration lists as a JSON-able dict."""
        return {
            "sea": self.sea,
            "vrmse": self.vrmse,
            "dtwd": self.dtwd,
            "final_dist_max": self.final_dist_max,
            "converged": self.converged,
            "sea_per_demo": self.sea_per_demo.tolist(),
            "dtwd_per_demo": self.dtwd_per_demo.tolist(),
            "final_dist_per_demo": self.final_dist_per_demo.tolist(),
            "rollout_s": self.rollout_s,
            "rollout_us_per_step": 1e6 * self.rollout_s / max(self.rollout_steps, 1),
        }


def evaluate_primitive(
    primitive: Any,
    test_demos: Sequence[Demonstration],
    *,
    horizon: int = CONVERGENCE_HORIZON,
    tol: float = CONVERGENCE_TOL,
) -> Evaluation:
    """Reproduce every test demonstration with ``primitive`` and compute the metrics.

    Args:
        primitive: A learned primitive with ``velocity(x)`` for (n, d) states, ``goal``
            (d,), and ``rollout(x0, dt, n_steps)`` returning an object with ``x`` (m, d).
        test_demos: Demonstrations to reproduce, of the primitive's dimension.
        horizon: Convergence is judged after ``horizon`` times each demonstration's
            length.
        tol: Distance to ``primitive.goal`` under which a run counts as converged
            [data units].

    Returns:
        The :class:`Evaluation`.

    Raises:
        ParameterError: If ``test_demos`` is empty or ``horizon < 1``.
    """
    if not test_demos:
        raise ParameterError("expected at least one test demonstration, got none")
    if horizon < 1:
        raise ParameterError(f"expected horizon >= 1, got {horizon}")
    goal = np.asarray(primitive.goal, dtype=float)
    seas, dtws, finals, repros = [], [], [], []
    rollout_s = 0.0
    rollout_steps = 0
    with np.errstate(over="ignore", invalid="ignore"):
        for demo in test_demos:
            n = demo.n_samples
            steps = horizon * (n - 1)
            tic = time.perf_counter()
            long_run = np.asarray(primitive.rollout(demo.x[0], demo.mean_dt, n_steps=steps).x)
            rollout_s += time.perf_counter() - tic
            rollout_steps += steps
            repro = _padded(long_run[:n], n)
            repros.append(repro)
            if np.all(np.isfinite(repro)):
                sea = swept_error_area(demo.x, repro)  # NaN if a run-away overflowed
                seas.append(sea if np.isfinite(sea) else np.inf)
                dtws.append(_dtw_or_inf(repro, demo.x))
            else:
                seas.append(np.inf)
                dtws.append(np.inf)
            end = long_run[-1]
            finals.append(final_distance(end, goal) if np.all(np.isfinite(end)) else np.inf)
        x_all = np.concatenate([demo.x for demo in test_demos])
        xdot_all = np.concatenate([demo.xdot for demo in test_demos])
        v_pred = np.asarray(primitive.velocity(x_all), dtype=float)
        vrmse = velocity_rmse(v_pred, xdot_all) if np.all(np.isfinite(v_pred)) else np.inf
    finals_arr = np.asarray(finals, dtype=float)
    return Evaluation(
        sea=float(np.mean(seas)),
        vrmse=float(vrmse),
        dtwd=float(np.mean(dtws)),
        final_dist_max=float(finals_arr.max()),
        converged=bool(np.all(finals_arr <= tol)),
        sea_per_demo=np.asarray(seas, dtype=float),
        dtwd_per_demo=np.asarray(dtws, dtype=float),
        final_dist_per_demo=finals_arr,
        reproductions=tuple(repros),
        rollout_s=rollout_s,
        rollout_steps=rollout_steps,
    )


def _dtw_or_inf(a: np.ndarray, b: np.ndarray) -> float:
    """DTW distance, or inf when a run-away reproduction makes every local cost overflow."""
    try:
        return dtw_distance(a, b)
    except ValueError as exc:  # dtw-python: "No warping path found ..." on infinite costs
        if "warping path" not in str(exc):
            raise
        return np.inf


def _padded(x: np.ndarray, n: int) -> np.ndarray:
    """Return ``x`` with n rows: a rollout that stopped early is held at its last state."""
    if x.shape[0] >= n:
        return x[:n]
    return np.concatenate([x, np.repeat(x[-1:], n - x.shape[0], axis=0)])


#: Random starts drawn in a state-dependent model's certified region (issue 3's protocol).
REGION_STARTS = 200

#: Region starts run until converged, for at most this many times ``n_steps``.
REGION_HORIZON = 20


def evaluate_region_starts(
    primitive: Any, dt: float, n_steps: int, *, n_starts: int = REGION_STARTS, seed: int = 0,
    tol: float = CONVERGENCE_TOL,
) -> dict[str, Any]:
    """Roll out ``n_starts`` random starts of a ``cdsp-sd`` model's certified region.

    Args:
        primitive: with ``sample_certified_region(n, seed)`` and ``rollout``.
        dt: Euler step [s].
        n_steps: the usual rollout length; region starts run until converged, for at most
            ``REGION_HORIZON * n_steps`` steps.
        tol: convergence tolerance [data units].

    Returns:
        ``{"region_starts", "region_starts_converged", "region_final_dist_max",
        "region_start_warnings"}``: the last is 1 if a rollout left the certified region
        (a RegionWarning; none should, the region is forward invariant), else 0.
    """
    import warnings

    from cdsp.exceptions import RegionWarning

    starts = primitive.sample_certified_region(n_starts, seed=seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RegionWarning)
        # until converged (capped): the certificate promises the goal from the region, not a
        # time, and starts far out in a large region may need longer than the demonstrations
        run = primitive.rollout(starts, dt, until_converged=True, tol=tol, max_steps=REGION_HORIZON * n_steps)
    finals = np.linalg.norm(np.asarray(run.x)[-1] - np.asarray(run.goal)[-1], axis=1)
    finals = np.where(np.isfinite(finals), finals, np.inf)
    return {
        "region_starts": int(len(starts)),
        "region_starts_converged": int(np.sum(finals <= tol)),
        "region_final_dist_max": float(finals.max()),
        "region_start_warnings": sum(issubclass(w.category, RegionWarning) for w in caught),
        "region_steps": int(len(run.t) - 1),
    }
