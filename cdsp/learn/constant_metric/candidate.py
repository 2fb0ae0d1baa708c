"""One constant-metric candidate: its parameters, its certificate check and its scores."""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import CertificateError
from cdsp.learn.scoring import MixtureField, data_reproduction_sea, velocity_mse
from cdsp.learn.training_data import TrainingData
from cdsp.primitives.position import PositionPrimitive


def certificate_refusal(mixture, a, metric, gamma: float, method: str) -> str | None:
    """Why the whole certificate check refuses (mixture, A_k, M, gamma), or None when it passes.

    The check is the one every certified :class:`~cdsp.primitives.position.PositionPrimitive`
    runs when it is built (so a candidate is held to what the model will be): max eig < 0 is
    not enough, e.g. an LMI within rounding of 0 or a nearly singular M is refused.
    """
    try:
        PositionPrimitive(goal=np.zeros(mixture.dim), length_scale=1.0, time_scale=1.0, mixture=mixture, a=a,
                          metric=metric, gamma=gamma, method=method)  # fmt: skip
    except CertificateError as exc:
        return str(exc)
    return None


@dataclasses.dataclass
class Candidate:
    """One solution considered by a constant-metric fit: its parameters and how well it reproduces.

    Attributes:
        label: what produced it (``"regression K=6"``, ``"joint K=6"``).
        worst: the largest LMI eigenvalue (< 0 for a certified candidate).
        status, iterations: of its final solve.
        mse, reproduction_sea: its scores (inf until scored; only certified candidates are).
        worse_than_baseline: it fits the velocities worse than the linear baseline.
        refused_by_check: why the whole certificate check refused it, if it did.
    """

    label: str
    mixture: GaussianMixture
    a: np.ndarray
    metric: np.ndarray
    worst: float
    status: str
    iterations: int
    mse: float = np.inf
    reproduction_sea: float = np.inf
    worse_than_baseline: bool = False
    refused_by_check: str | None = None

    @property
    def certifiable(self) -> bool:
        """Whether the candidate passes the whole certificate check (not only max eig < 0)."""
        return self.worst < 0 and self.refused_by_check is None

    def score(self, data: TrainingData, gamma: float, method: str) -> None:
        """Velocity error and reproduction error, only for candidates that pass the certificate check."""
        if self.worst < 0:
            self.refused_by_check = certificate_refusal(self.mixture, self.a, self.metric, gamma, method)
            if self.refused_by_check is not None:
                return
            field = MixtureField(self.mixture, self.a)
            self.mse = velocity_mse(field, data.z, data.v)
            self.reproduction_sea = data_reproduction_sea(field, data)

    def compare_with_baseline(self, entry: dict, baseline: float) -> None:
        """Record (here and in its stage entry) whether it fits the velocities worse than ``-c z``."""
        self.worse_than_baseline = bool(self.certifiable and not self.mse <= baseline)
        if self.refused_by_check is not None:
            entry["refused"] = f"certificate check: {self.refused_by_check}"
        if self.worse_than_baseline:
            entry["refused"] = f"velocity error {self.mse:.4g} above the linear baseline's {baseline:.4g}"
