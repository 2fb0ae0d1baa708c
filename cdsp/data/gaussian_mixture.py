"""Gaussian mixtures over positions: the responsibilities h_k(x) of a primitive's field.

A model stores one (:class:`GaussianMixture`), evaluated for many states at once at every
rollout step. Learning one (EM on [x; xdot], the regression matrices) is
:mod:`cdsp.learn.em`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.exceptions import ParameterError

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

    @property
    def whitening(self) -> tuple[np.ndarray, np.ndarray]:
        """(K, d, d) inverse Cholesky factors of the covariances and (K,) log normalisers: what
        :meth:`log_weights` evaluates, for code that evaluates it elsewhere (a CasADi rollout)."""
        return self._inv_chol, self._log_norm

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
