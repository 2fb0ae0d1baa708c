"""Gaussian mixtures: EM initialisation on [x; xdot], responsibilities, regression matrices.

EM is scikit-learn's :class:`sklearn.mixture.GaussianMixture` (well kept, deterministic for
a seed); this module only adds what the dynamical system needs on top of it: the
position-marginal responsibilities h_k(x) evaluated for many states at once, and the
Gaussian-mixture-regression matrices A_k, b_k of ``xdot = sum_k h_k(x) (A_k x + b_k)``.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.exceptions import DemonstrationError, ParameterError

#: Candidate numbers of components tried when K is chosen by BIC.
DEFAULT_BIC_RANGE = tuple(range(3, 11))


_readonly = readonly_copy


@dataclasses.dataclass(frozen=True, eq=False)
class GaussianMixture:
    """A Gaussian mixture over positions, used for the responsibilities h_k(x).

    Attributes:
        priors: shape (K,), non-negative, summing to one.
        means: shape (K, d).
        covariances: shape (K, d, d), symmetric positive definite.
    """

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray

    def __post_init__(self) -> None:
        priors = _readonly(self.priors)
        means = _readonly(self.means)
        covariances = _readonly(self.covariances)
        k = priors.shape[0] if priors.ndim == 1 else -1
        if k < 1 or means.ndim != 2 or means.shape[0] != k:
            raise ParameterError(
                f"expected priors (K,) and means (K, d), got {priors.shape} and {means.shape}"
            )
        d = means.shape[1]
        if covariances.shape != (k, d, d):
            raise ParameterError(f"expected covariances of shape ({k}, {d}, {d}), got {covariances.shape}")
        if not (np.all(np.isfinite(priors)) and np.all(np.isfinite(means)) and np.all(np.isfinite(covariances))):
            raise ParameterError("mixture parameters contain NaN or inf")
        if np.any(priors < 0) or not np.isclose(priors.sum(), 1.0, atol=1e-9):
            raise ParameterError(f"priors must be non-negative and sum to 1, got sum {priors.sum():.6g}")
        try:
            chol = np.linalg.cholesky(covariances)
        except np.linalg.LinAlgError:
            raise ParameterError("covariances must be symmetric positive definite") from None
        object.__setattr__(self, "priors", priors)
        object.__setattr__(self, "means", means)
        object.__setattr__(self, "covariances", covariances)
        # Cached inverse Cholesky factors: responsibilities are evaluated at every rollout step.
        inv_chol = np.linalg.inv(chol)
        log_norm = np.log(priors + 1e-300) - np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        object.__setattr__(self, "_inv_chol", _readonly(inv_chol))
        object.__setattr__(self, "_log_norm", _readonly(log_norm))

    @property
    def n_components(self) -> int:
        return int(self.priors.shape[0])

    @property
    def dim(self) -> int:
        return int(self.means.shape[1])

    def log_weights(self, x: np.ndarray) -> np.ndarray:
        """log(pi_k N(x; mu_k, Sigma_k)) up to a constant shared by all components.

        Args:
            x: shape (n, d).

        Returns:
            shape (n, K).
        """
        diff = x[:, None, :] - self.means[None, :, :]  # (n, K, d)
        y = np.einsum("kij,nkj->nki", self._inv_chol, diff)
        return self._log_norm[None, :] - 0.5 * np.einsum("nki,nki->nk", y, y)

    def responsibilities(self, x: np.ndarray) -> np.ndarray:
        """h_k(x): posterior probability of each component, for many states at once.

        Args:
            x: shape (n, d) or (d,).

        Returns:
            shape (n, K) (or (K,) for a single state); rows sum to one.
        """
        x = np.asarray(x, dtype=np.float64)
        single = x.ndim == 1
        logw = self.log_weights(np.atleast_2d(x))
        logw -= logw.max(axis=1, keepdims=True)
        h = np.exp(logw)
        h /= h.sum(axis=1, keepdims=True)
        return h[0] if single else h

    def to_dict(self) -> dict:
        return {
            "priors": self.priors.tolist(),
            "means": self.means.tolist(),
            "covariances": self.covariances.tolist(),
        }

    @classmethod
    def from_dict(cls, data: dict) -> GaussianMixture:
        return cls(
            priors=np.asarray(data["priors"], dtype=np.float64),
            means=np.asarray(data["means"], dtype=np.float64),
            covariances=np.asarray(data["covariances"], dtype=np.float64),
        )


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
        with warnings.catch_warnings():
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
