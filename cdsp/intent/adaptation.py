"""Online adaptation of the motion model to a new person, reach by reach (our alternative to
the seed's per-frame RISE weight laws, :mod:`cdsp.intent.rise`).

The seed's laws are driven by the identification error ``x~`` of a 30 Hz loop on measurements
whose noise is of the size of the model error, and by the intention estimate while it is still
wrong (``cdsp bench intent`` compares both on new subjects, with a gain sweep). Here instead:

- after each reach, the reach becomes a demonstration labelled by the estimator's own final
  intention estimate (no ground truth: by the end of a reach the hand is at the goal and the
  estimate is at its most reliable); its moving frames (palm speed above ``min_speed``) give
  samples ``(x_t, g_hat, (x_{t+1} - x_t) / Ts)``, the offline training's targets;
- the output layer W is refitted by recursive least squares on all of the person's samples so
  far, shrunk towards the offline W: ``W = argmin sum |y - W^T sigma(U^T s)|^2 +
  prior_weight |W - W_0|^2``. The hidden layer U stays (it carries the goal-relative
  structure); the problem is linear in W, so the recursion is exact (sufficient statistics).

``prior_weight`` is in units of samples: 30 was chosen on 4 validation subjects (20 reaches
each) separate from the benchmark's, with the earlier, shorter simulated reaches.
"""

from __future__ import annotations

import numpy as np

from cdsp.exceptions import ParameterError
from cdsp.intent.network import SigmoidNetwork, sigmoid


class SubjectAdaptation:
    """Output-layer least squares on a person's self-labelled reaches, with the offline W as prior.

    Args:
        network: the offline model.
        ts: frame period [s].
        prior_weight: weight of ``|W - W_0|^2`` [samples].
        min_speed: palm speed [m/s] above which a frame is used.
        palm: slice of the palm position in the state.
    """

    def __init__(self, network: SigmoidNetwork, ts: float, *, prior_weight: float = 30.0, min_speed: float = 0.1,
                 palm: slice = slice(9, 12)) -> None:
        if not (np.isfinite(prior_weight) and prior_weight > 0):
            raise ParameterError(f"prior_weight must be a positive number, got {prior_weight}")
        if not (np.isfinite(ts) and ts > 0):
            raise ParameterError(f"ts must be a positive number of seconds, got {ts}")
        self.offline = network
        self.ts = float(ts)
        self.prior_weight = float(prior_weight)
        self.min_speed = float(min_speed)
        self.palm = palm
        self.reset()

    def reset(self) -> None:
        """Forget the person: back to the offline W."""
        h = self.offline.n_hidden
        self.gram = self.prior_weight * np.eye(h)  # lambda I + sum sigma sigma^T
        self.moment = self.prior_weight * self.offline.w.copy()  # lambda W_0 + sum sigma y^T
        self.n_samples = 0
        self.network = self.offline

    def add_reach(self, states: np.ndarray, goal: np.ndarray) -> int:
        """Learn from one reach's states (T, n_x) [m, m/s] labelled with ``goal`` (3,); returns samples used."""
        x = np.asarray(states, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.offline.n_x or not np.all(np.isfinite(x)):
            raise ParameterError(f"expected finite states of shape (T, {self.offline.n_x}), got {x.shape}")
        if goal.shape != (self.offline.n_g,) or not np.all(np.isfinite(goal)):
            raise ParameterError(f"expected a finite goal of shape ({self.offline.n_g},), got {goal.shape}")
        if len(x) < 2:
            return 0
        speed = np.linalg.norm(np.diff(x[:, self.palm], axis=0), axis=1) / self.ts
        use = np.flatnonzero(speed > self.min_speed)
        if use.size == 0:
            return 0
        inputs = x[use]
        targets = (x[use + 1] - x[use]) / self.ts
        hidden = sigmoid(self.offline.activations(inputs, np.broadcast_to(goal, (len(use), len(goal)))))
        self.gram += hidden.T @ hidden
        self.moment += hidden.T @ targets
        self.n_samples += len(use)
        self.network = self.offline.with_weights(w=np.linalg.solve(self.gram, self.moment))
        return int(use.size)


def one_step_error(network: SigmoidNetwork, states: np.ndarray, goal: np.ndarray, ts: float,
                   rows: slice = slice(12, 24)) -> float:
    """RMS of ``x_{t+1} - f(x_t, g)`` over ``rows`` (default: the velocities) of one state sequence.

    The identification error used to show what adaptation does: on true simulator states it
    measures the model error itself, free of measurement noise.
    """
    x = np.asarray(states, dtype=np.float64)
    if len(x) < 2:
        raise ParameterError(f"expected at least 2 states, got {len(x)}")
    goals = np.broadcast_to(np.asarray(goal, dtype=np.float64), (len(x) - 1, network.n_g))
    residual = x[1:] - x[:-1] - ts * network(x[:-1], goals)
    return float(np.sqrt(np.mean(residual[:, rows] ** 2)))
