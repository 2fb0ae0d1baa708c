"""Baselines of the seed's comparison: nearest goal, and an unsupervised GMM estimator.

- :func:`nearest_goal`: at every frame, the candidate closest to the palm (seed: "the goal
  location that has the least Euclidean distance to the reaching hand").
- :class:`GmmLibraryEstimator`: in the spirit of the two-layer unsupervised GMM method the
  seed compares with (its ref. [38]), simplified: it needs no training set and builds, from
  the unlabelled reaches it has watched, a library of motion classes, each a Gaussian mixture
  (scikit-learn) over palm positions plus the class's mean end point. During a reach, the class
  under which the palm positions seen so far are most likely names the goal (the candidate
  nearest its end point) when that likelihood is high enough; otherwise the estimator falls
  back to the nearest goal. After each reach, the reach joins the class whose end point is
  within ``merge_radius`` of its own (the class's mixture is refitted) or founds a new class.
"""

from __future__ import annotations

import numpy as np
from sklearn.mixture import GaussianMixture

from cdsp.intent.anie import check_goals, check_measurements


def nearest_goal(palm: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Index of the candidate nearest the palm at each frame: palm (T, 3), goals (k, 3) -> (T,)."""
    palm = check_measurements(palm, 3)
    goals = check_goals(goals)
    return np.argmin(np.linalg.norm(palm[:, None, :] - goals[None], axis=2), axis=1)


class GmmLibraryEstimator:
    """Unsupervised library of GMM motion classes (see the module docstring).

    Args:
        merge_radius: end points closer than this share a class [m].
        min_log_density: mean log density of the palm points (per point) above which a class
            is trusted [log(1/m^3)].
        max_components: mixture components per class.
        seed: scikit-learn random state.
    """

    def __init__(self, merge_radius: float = 0.06, min_log_density: float = 2.0, max_components: int = 3, seed: int = 0) -> None:
        self.merge_radius = float(merge_radius)
        self.min_log_density = float(min_log_density)
        self.max_components = int(max_components)
        self.seed = int(seed)
        self.classes: list[dict] = []

    def infer(self, palm: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Goal index per frame for a reach's palm positions (T, 3) [m] and candidates (k, 3)."""
        palm = check_measurements(palm, 3)
        goals = check_goals(goals)
        fallback = nearest_goal(palm, goals)
        if not self.classes:
            return fallback
        # Cumulative mean log density of the points seen so far under each class.
        dens = np.stack([c["gmm"].score_samples(palm) for c in self.classes], axis=1)  # (T, C)
        mean_dens = np.cumsum(dens, axis=0) / np.arange(1, len(palm) + 1)[:, None]
        best = np.argmax(mean_dens, axis=1)
        trusted = mean_dens[np.arange(len(palm)), best] > self.min_log_density
        ends = np.array([c["end"] for c in self.classes])
        class_goal = np.argmin(np.linalg.norm(ends[:, None] - goals[None], axis=2), axis=1)
        return np.where(trusted, class_goal[best], fallback)

    def learn(self, palm: np.ndarray) -> None:
        """Add a watched reach (unlabelled palm positions, (T, 3)) to the library."""
        palm = check_measurements(palm, 3)
        end = palm[-1]
        for c in self.classes:
            if np.linalg.norm(c["end"] - end) < self.merge_radius:
                c["paths"].append(palm)
                c["end"] = np.mean([path[-1] for path in c["paths"]], axis=0)
                c["gmm"] = self._fit(np.vstack(c["paths"]))
                return
        self.classes.append({"paths": [palm], "end": end, "gmm": self._fit(palm)})

    def _fit(self, points: np.ndarray) -> GaussianMixture:
        k = max(1, min(self.max_components, len(points) // 10))
        return GaussianMixture(k, covariance_type="full", reg_covar=1e-4, random_state=self.seed).fit(points)
