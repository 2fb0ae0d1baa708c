"""Tests of cdsp.certificates.contraction: the numerical LMI check."""

from __future__ import annotations

import numpy as np
import pytest

from cdsp.certificates.contraction import (
    is_positive_definite,
    lmi_matrices,
    lmi_max_eigenvalue,
    metric_condition_number,
)


def test_identity_metric_gives_the_seds_condition():
    """With M = I the check is the largest eigenvalue of A + A^T + gamma I."""
    a = np.array([[[-2.0, 1.0], [0.0, -1.0]]])
    expected = np.linalg.eigvalsh(a[0] + a[0].T + 0.5 * np.eye(2)).max()
    assert lmi_max_eigenvalue(a, np.eye(2), 0.5) == pytest.approx(expected)


def test_a_metric_can_certify_what_the_identity_cannot():
    """A stable but non-normal A fails with M = I and passes with its Lyapunov metric."""
    from scipy.linalg import solve_continuous_lyapunov

    a = np.array([[-1.0, 10.0], [0.0, -1.0]])
    assert lmi_max_eigenvalue(a[None], np.eye(2), 0.1) > 0
    m = solve_continuous_lyapunov(a.T, -np.eye(2))  # A^T M + M A = -I
    assert lmi_max_eigenvalue(a[None], m, 0.1 / np.linalg.eigvalsh(m).max() * 0.9) < 0


def test_matrices_are_symmetric_and_helpers():
    """lmi_matrices returns symmetric matrices; PD and condition-number helpers behave."""
    rng = np.random.default_rng(0)
    q = lmi_matrices(rng.normal(size=(4, 3, 3)), np.eye(3) * 2, 1.0)
    np.testing.assert_allclose(q, np.swapaxes(q, 1, 2))
    assert is_positive_definite(np.diag([1.0, 2.0])) and not is_positive_definite(np.diag([1.0, -2.0]))
    assert metric_condition_number(np.diag([1.0, 4.0])) == pytest.approx(4.0)
