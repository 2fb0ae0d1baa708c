"""G-MMIE: gaze prior and multiple-model filtering (seed chapter 3; only its outline is in
the seed text, so the details below are our choices).

- Reaching model (:class:`ReachingModel`): the palm's motion as a contracting dynamical
  system learned by :func:`cdsp.fit` (method ``"cdsp"``: a contraction certificate towards
  the goal) from the training reaches' palm positions, translated onto a common goal
  (``align_goals``: the model lives in goal-centred coordinates). One model per candidate
  goal is :meth:`cdsp.PositionPrimitive.with_goal`, which moves the equilibrium and keeps the
  certificate.
- A bank of EKFs, one per candidate, on the palm position ``p_t = p_{t-1} + Ts f_g(p_{t-1}) + w``
  measured as ``z = R p + v`` (the palm block of ANIE's measurement).
- Posterior over goals from the innovation likelihoods, started from a prior (gaze, or
  uniform). A small probability ``switch_rate`` per frame of moving to another goal (a Markov
  chain on the goals, as in an interacting multiple-model filter without state mixing) keeps
  the posterior able to follow a change of mind.
- Estimate: the maximum a posteriori goal. A *switch* is reported when the MAP goal changes
  after having held with posterior above ``switch_confidence`` for ``switch_hold`` frames.
- The first-order model predicts motion even while the hand rests, so likelihoods are used
  only from the first frame whose measured palm speed exceeds ``onset_speed`` (before that the
  estimate is the prior's MAP).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from cdsp._keywords import check_keywords, keyword_names
from cdsp.data.demonstration import Demonstration
from cdsp.exceptions import ParameterError
from cdsp.intent.anie import check_goals, check_measurements
from cdsp.intent.gaze import uniform_prior
from cdsp.primitives.position import PositionPrimitive


class ReachingModel:
    """The palm's contracting reaching dynamics, learned once and moved to any goal.

    Args:
        primitive: a position primitive in R^3 (metres, seconds).
        process_noise: per-step palm process noise covariance, shape (3, 3) [m^2].
    """

    def __init__(self, primitive: PositionPrimitive, process_noise: np.ndarray) -> None:
        if primitive.dim != 3:
            raise ParameterError(f"the reaching model must be 3-D, got dimension {primitive.dim}")
        self.primitive = primitive
        self.process_noise = np.asarray(process_noise, dtype=np.float64)

    @classmethod
    def fit(cls, palm_paths: Sequence[np.ndarray], goals: Sequence[np.ndarray], dt: float, **fit_options) -> ReachingModel:
        """Learn from palm paths (each (n, 3) [m], sampled every ``dt`` s) and their goals.

        The per-step process noise is the covariance of the one-step Euler residuals of the
        learned field on the training paths.
        """
        from cdsp.learn import fit

        check_keywords("ReachingModel.fit", fit_options, keyword_names(fit, exclude=("demos", "method", "align_goals")))
        if len(palm_paths) == 0:
            raise ParameterError("expected at least one training path, got none")
        demos = []
        for i, (path, goal) in enumerate(zip(palm_paths, goals)):
            path = np.asarray(path, dtype=np.float64)
            t = dt * np.arange(len(path))
            demos.append(Demonstration.from_positions(t, path, goal=np.asarray(goal, dtype=np.float64), label=f"reach[{i}]"))
        # The reaches go to different goals by design: align them whatever their spread.
        options = {"n_components": (4, 6), "seed": 0, "max_goal_spread": np.inf, **fit_options}
        primitive = fit(demos, method="cdsp", align_goals=True, **options)
        residuals = []
        for path, goal in zip(palm_paths, goals):
            moved = primitive.with_goal(np.asarray(goal, dtype=np.float64))
            residuals.append(path[1:] - path[:-1] - dt * moved.velocity(path[:-1]))
        res = np.vstack(residuals)
        return cls(primitive, np.cov(res.T) + 1e-8 * np.eye(3))

    def velocities(self, p: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Field of each goal's model at the matching palm position: p (k, 3), goals (k, 3)."""
        # The field translates with the goal: f_g(p) = f_{g0}(p - g + g0).
        g0 = self.primitive.goal
        return self.primitive.velocity(p - goals + g0)


@dataclasses.dataclass(frozen=True)
class GmmieResult:
    """Per-frame output of :meth:`Gmmie.infer`.

    Attributes:
        indices: MAP goal per frame, shape (T,).
        posterior: posterior over goals per frame, shape (T, k).
        switches: frames at which a switch between goals was detected.
        frame_seconds: compute time per frame, shape (T,) [s].
    """

    indices: np.ndarray
    posterior: np.ndarray
    switches: tuple[int, ...]
    frame_seconds: np.ndarray


class Gmmie:
    """Bank of EKFs (one per candidate goal) with a gaze prior.

    Args:
        model: the reaching model.
        rotation: camera rotation R (the palm measurement is ``R p``), shape (3, 3).
        measurement_noise: palm measurement covariance, shape (3, 3) [m^2] or a scalar variance.
        ts: frame period [s].
        switch_rate: probability per frame of moving to another goal.
        onset_speed: palm speed [m/s] from which likelihoods are used.
        switch_hold, switch_confidence: switch detection settings.
    """

    def __init__(self, model: ReachingModel, rotation, measurement_noise, *, ts: float = 1.0 / 30.0,
                 switch_rate: float = 0.02, onset_speed: float = 0.25, switch_hold: int = 5,
                 switch_confidence: float = 0.6) -> None:
        self.model = model
        self.rotation = np.asarray(rotation, dtype=np.float64)
        r = np.asarray(measurement_noise, dtype=np.float64)
        self.r = r * np.eye(3) if r.ndim == 0 else r
        self.ts = float(ts)
        if not 0.0 <= switch_rate < 1.0:
            raise ParameterError(f"switch_rate must be in [0, 1), got {switch_rate}")
        self.switch_rate = float(switch_rate)
        self.onset_speed = float(onset_speed)
        self.switch_hold = int(switch_hold)
        self.switch_confidence = float(switch_confidence)

    def infer(self, palm_z, palm_velocity_z, goals, prior=None) -> GmmieResult:
        """Run over a reach.

        Args:
            palm_z: palm position measurements ``R p + v`` (camera frame, shifted), shape (T, 3).
            palm_velocity_z: palm velocity measurements (camera frame), shape (T, 3).
            goals: candidate goals, shape (k, 3) [m, robot frame].
            prior: prior over the goals, shape (k,) (default uniform).

        Returns:
            The :class:`GmmieResult`.
        """
        goals = check_goals(goals)
        z = check_measurements(palm_z, 3)
        v = check_measurements(palm_velocity_z, 3)
        if len(v) != len(z):
            raise ParameterError(f"expected as many velocity as position frames, got {len(v)} and {len(z)}")
        k, n = len(goals), len(z)
        prior = uniform_prior(k) if prior is None else np.asarray(prior, dtype=np.float64)
        if prior.shape != (k,) or not np.all(np.isfinite(prior)) or np.any(prior < 0) or not prior.sum() > 0:
            raise ParameterError(f"expected a non-negative prior of shape ({k},), got {prior.shape}")
        log_post = np.log(np.maximum(prior / prior.sum(), 1e-300))
        rot = self.rotation
        x = np.repeat((z[0] @ rot)[None], k, axis=0)  # p = R^T z
        p = np.repeat(self.r[None], k, axis=0)
        q = self.model.process_noise
        eye = np.eye(3)
        eps = 1e-5
        moving = False
        indices = np.empty(n, dtype=int)
        posterior = np.empty((n, k))
        seconds = np.zeros(n)
        post = np.exp(log_post - log_post.max())
        posterior[0] = post / post.sum()
        indices[0] = int(np.argmax(posterior[0]))
        switches: list[int] = []
        held, last = 0, indices[0]
        for t in range(1, n):
            tic = time.perf_counter()
            # Jacobians of all k fields at once, by central differences (4 evaluations each side).
            probes = np.concatenate([x[:, None, :], x[:, None, :] + eps * eye, x[:, None, :] - eps * eye], axis=1)
            vel = self.model.velocities(probes.reshape(-1, 3), np.repeat(goals, 7, axis=0)).reshape(k, 7, 3)
            jac = eye + self.ts * (vel[:, 1:4] - vel[:, 4:7]).transpose(0, 2, 1) / (2 * eps)
            x_pred = x + self.ts * vel[:, 0]
            p_pred = jac @ p @ jac.transpose(0, 2, 1) + q
            s = rot @ p_pred @ rot.T + self.r
            innovation = z[t] - x_pred @ rot.T
            s_inv = np.linalg.inv(s)
            gain = p_pred @ rot.T @ s_inv
            x = x_pred + np.einsum("kij,kj->ki", gain, innovation)
            p = p_pred - gain @ rot @ p_pred
            moving = moving or float(np.linalg.norm(v[t])) > self.onset_speed
            if moving:
                mixed = np.exp(log_post - log_post.max())
                mixed /= mixed.sum()
                mixed = (1.0 - self.switch_rate) * mixed + self.switch_rate / k
                quad = np.einsum("ki,kij,kj->k", innovation, s_inv, innovation)
                log_lik = -0.5 * quad - 0.5 * np.log(np.linalg.det(s))
                log_post = np.log(mixed) + log_lik
            post = np.exp(log_post - log_post.max())
            posterior[t] = post / post.sum()
            indices[t] = int(np.argmax(posterior[t]))
            if indices[t] != last and held >= self.switch_hold:
                switches.append(t)
            held = held + 1 if indices[t] == last and posterior[t, last] > self.switch_confidence else (0 if indices[t] != last else held)
            last = indices[t]
            seconds[t] = time.perf_counter() - tic
        return GmmieResult(indices=indices, posterior=posterior, switches=tuple(switches), frame_seconds=seconds)
