"""EM of the joint mixture on [x; xdot]: where every fit starts.

EM is scikit-learn's :class:`sklearn.mixture.GaussianMixture` (well kept, deterministic for
a seed); this module adds what the dynamical system needs on top of it: the position
marginal (the responsibilities h_k(x) of :class:`cdsp.data.gaussian_mixture.GaussianMixture`)
and the Gaussian-mixture-regression matrices A_k, b_k of ``xdot = sum_k h_k(x) (A_k x + b_k)``.
"""

from __future__ import annotations

import dataclasses
import threading
import warnings

import numpy as np

from cdsp.data.gaussian_mixture import GaussianMixture
from cdsp.exceptions import DemonstrationError, ParameterError

#: Candidate numbers of components tried when K is chosen by BIC.
DEFAULT_BIC_RANGE = tuple(range(3, 11))

#: catch_warnings changes the process's warning filters (not thread-safe before Python 3.14): two
#: EM fits in threads at once (cdsp-warp's two branches) could leave the other's filter behind.
_WARNINGS_LOCK = threading.Lock()


@dataclasses.dataclass(frozen=True, eq=False)
class JointMixture:
    """A Gaussian mixture over [x; xdot] as returned by EM.

    Attributes:
        priors: shape (K,).
        means: shape (K, 2d).
        covariances: shape (K, 2d, 2d).
        bic: Bayesian information criterion of the fit (lower is better).
    """

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    bic: float

    @property
    def dim(self) -> int:
        return int(self.means.shape[1] // 2)

    @property
    def n_components(self) -> int:
        return int(self.priors.shape[0])

    def position_marginal(self) -> GaussianMixture:
        """The mixture of the position block, which gives h_k(x)."""
        d = self.dim
        return GaussianMixture(self.priors / self.priors.sum(), self.means[:, :d], self.covariances[:, :d, :d])

    def regression(self) -> tuple[np.ndarray, np.ndarray]:
        """Gaussian mixture regression matrices of xdot on x.

        Returns:
            A: shape (K, d, d), ``A_k = Sigma_k^{xdot x} (Sigma_k^x)^{-1}``.
            b: shape (K, d), ``b_k = mu_k^{xdot} - A_k mu_k^x``.
        """
        d = self.dim
        sxx = self.covariances[:, :d, :d]
        svx = self.covariances[:, d:, :d]
        a = np.linalg.solve(sxx, np.swapaxes(svx, 1, 2)).swapaxes(1, 2)  # svx @ inv(sxx)
        b = self.means[:, d:] - np.einsum("kij,kj->ki", a, self.means[:, :d])
        return a, b


def fit_joint_mixture(
    x: np.ndarray,
    xdot: np.ndarray,
    n_components: int | str = "bic",
    *,
    seed: int = 0,
    bic_range: tuple[int, ...] = DEFAULT_BIC_RANGE,
    reg_covar: float = 1e-4,
    n_init: int = 1,
) -> JointMixture:
    """EM on the joint data [x; xdot] (scikit-learn), fixed K or K chosen by BIC.

    Args:
        x: shape (n, d) positions (in the scaled, goal-centred frame used for learning).
        xdot: shape (n, d) velocities.
        n_components: a positive int, or ``"bic"`` to pick K in ``bic_range`` by the lowest BIC.
        seed: random state of EM (a fit is deterministic for a given seed).
        bic_range: candidates for ``"bic"``.
        reg_covar: added to the covariance diagonals (keeps components from collapsing).
        n_init: EM restarts per K (the best likelihood is kept).

    Returns:
        The fitted joint mixture.
    """
    # Imported here: scikit-learn takes ~0.5 s to import and only fitting needs it.
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.mixture import GaussianMixture as SkGaussianMixture

    data = np.hstack([x, xdot])
    if isinstance(n_components, str):
        if n_components != "bic":
            raise ParameterError(f"n_components must be a positive int or 'bic', got {n_components!r}")
        candidates = tuple(k for k in bic_range if k <= data.shape[0] // 2)
    else:
        if int(n_components) != n_components or n_components < 1:
            raise ParameterError(f"n_components must be a positive int or 'bic', got {n_components!r}")
        candidates = (int(n_components),)
    if not candidates or candidates[0] * 2 > data.shape[0]:
        raise DemonstrationError(
            f"too few samples ({data.shape[0]}) for a mixture of {candidates[0] if candidates else '?'} components"
        )
    best: JointMixture | None = None
    for k in candidates:
        model = SkGaussianMixture(k, covariance_type="full", reg_covar=reg_covar, random_state=seed, n_init=n_init, max_iter=200)
        with _WARNINGS_LOCK, warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(data)
        fitted = JointMixture(
            priors=model.weights_.copy(),
            means=model.means_.copy(),
            covariances=model.covariances_.copy(),
            bic=float(model.bic(data)),
        )
        if best is None or fitted.bic < best.bic:
            best = fitted
    assert best is not None
    return best
