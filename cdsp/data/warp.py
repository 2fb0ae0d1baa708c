"""A diffeomorphism of R^d made of Gaussian-weighted translations: the learned coordinates of ``cdsp-warp``.

``phi = step_m o ... o step_1`` with ``step_i(z) = z + k_i(z) v_i`` and
``k_i(z) = exp(-|z - c_i|^2 / rho_i^2)``. The Jacobian of one step is ``I + v_i grad k_i^T``, whose
determinant is ``1 + grad k_i . v_i``; since ``|grad k_i| <= sqrt(2) exp(-1/2) / rho_i``, a step with
``|v_i| sqrt(2) exp(-1/2) / rho_i < 1`` has a Jacobian that is invertible everywhere. It is then
also one-to-one (on every line along ``v_i`` the scalar map ``s -> s + k_i`` is strictly increasing)
and onto (the displacement is bounded by ``|v_i|``): a diffeomorphism of R^d, and so is ``phi``.
The invertibility margin of a step is ``1 - |v_i| sqrt(2) exp(-1/2) / rho_i``; the certificate
(:mod:`cdsp.certificates.warp`) re-checks every step's margin from the stored numbers.

The inverse of a step moves back along ``v_i``: ``z = y - s v_i`` with ``s`` the root of the
scalar equation ``s = k_i(y - s v_i)``, whose derivative in ``s`` is at least the margin, so a
safeguarded Newton iteration on ``[0, 1]`` finds it to rounding.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any

import casadi as ca
import numpy as np

from cdsp._arrays import readonly_copy
from cdsp.exceptions import ParameterError

#: sqrt(2) exp(-1/2): the largest ``|grad exp(-|z|^2 / rho^2)|`` times rho.
SLOPE = float(np.sqrt(2.0) * np.exp(-0.5))

#: Safeguarded Newton iterations of one step's inverse, symbolic (fixed) and numeric (at most; it
#: stops when converged). Newton converges in a few from the start used; bisection halves the bracket.
_INVERSE_ITERATIONS = 8
_MAX_INVERSE_ITERATIONS = 60
#: States at least this many radii from a step's centre keep the amount at y itself (see :func:`_step_amount`).
_FAR = 8.0
#: Batches of at most this many states are evaluated by the warp's CasADi functions, larger ones by
#: NumPy: per state CasADi's virtual machine took 16 us for a 50-step warp and its Jacobian, NumPy
#: 1 us on 35000 states but 600 us on one (its per-call overhead, paid per step and operation).
_FEW_STATES = 8


@dataclasses.dataclass(frozen=True, eq=False)
class GaussianWarp:
    """``phi``, the composition of the steps ``z -> z + exp(-|z - c_i|^2 / rho_i^2) v_i`` in order.

    It acts on dimensionless coordinates (``cdsp-warp`` uses ``z = (x - goal) / L``).

    Attributes:
        centres: ``c_i``, shape (m, d).
        vectors: ``v_i``, shape (m, d).
        radii: ``rho_i`` > 0, shape (m,).
    """

    centres: np.ndarray
    vectors: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        centres, vectors = np.asarray(self.centres, dtype=np.float64), np.asarray(self.vectors, dtype=np.float64)
        radii = np.asarray(self.radii, dtype=np.float64)
        if centres.ndim != 2 or vectors.shape != centres.shape or radii.shape != (centres.shape[0],):
            raise ParameterError(f"a warp needs centres and vectors of one shape (m, d) and radii of shape (m,), got "
                                 f"{centres.shape}, {vectors.shape} and {radii.shape}")  # fmt: skip
        object.__setattr__(self, "centres", readonly_copy(centres))
        object.__setattr__(self, "vectors", readonly_copy(vectors))
        object.__setattr__(self, "radii", readonly_copy(radii))

    @classmethod
    def identity(cls, dim: int) -> GaussianWarp:
        """The warp with no steps."""
        return cls(np.zeros((0, dim)), np.zeros((0, dim)), np.zeros(0))

    @property
    def dim(self) -> int:
        return int(self.centres.shape[1])

    @property
    def n_steps(self) -> int:
        return int(self.radii.shape[0])

    def step_margins(self) -> np.ndarray:
        """Each step's invertibility margin ``1 - |v_i| sqrt(2) exp(-1/2) / rho_i``, shape (m,)."""
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return 1.0 - np.linalg.norm(self.vectors, axis=1) * SLOPE / self.radii

    def then(self, other: GaussianWarp) -> GaussianWarp:
        """``other o self``: this warp's steps, then ``other``'s."""
        return GaussianWarp(np.vstack([self.centres, other.centres]), np.vstack([self.vectors, other.vectors]),
                            np.concatenate([self.radii, other.radii]))  # fmt: skip

    def with_step(self, centre: np.ndarray, vector: np.ndarray, radius: float) -> GaussianWarp:
        """This warp followed by one more step."""
        return GaussianWarp(np.vstack([self.centres, centre]), np.vstack([self.vectors, vector]),
                            np.append(self.radii, radius))  # fmt: skip

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """``phi(z)`` for states of shape (n, d)."""
        return self.with_jacobian(z)[0]

    def with_jacobian(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``phi(z)`` and its Jacobian, shapes (n, d) and (n, d, d)."""
        y = np.array(np.atleast_2d(z), dtype=np.float64)
        if len(y) <= _FEW_STATES and self.n_steps:
            out, jac = self._functions.forward(y.T)
            # ca.vec stacks the Jacobian's columns: row-major (n, d, d) is the transpose of each
            return out.T, np.swapaxes(jac.T.reshape(len(y), self.dim, self.dim), 1, 2)
        return self._steps_with_jacobian(y)

    @functools.cached_property
    def at_origin(self) -> tuple[np.ndarray, np.ndarray]:
        """``phi(0)`` and ``J_phi(0)``, shapes (d,) and (d, d).

        By NumPy: a fit needs them for every candidate warp, and building the CasADi functions of
        one state (what a rollout runs) took longer than the rest of a candidate's scoring.
        """
        y, jac = self._steps_with_jacobian(np.zeros((1, self.dim)))
        return readonly_copy(y[0]), readonly_copy(jac[0])

    def _steps_with_jacobian(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jac = np.broadcast_to(np.eye(self.dim), (*y.shape, self.dim)).copy()
        for c, v, rho in zip(self.centres, self.vectors, self.radii, strict=True):
            k = np.exp(-np.sum((y - c) ** 2, axis=-1) / rho**2)
            grad = (-2.0 / rho**2) * k[..., None] * (y - c)
            # (I + v grad^T) J, without forming the product of two (d, d) matrices per state
            jac = jac + v[:, None] * np.einsum("...i,...ij->...j", grad, jac)[..., None, :]
            y = y + k[..., None] * v
        return y, jac

    def inverse(self, y: np.ndarray) -> np.ndarray:
        """``phi^-1(y)`` for states of shape (n, d): each step undone, last first (safeguarded Newton on its amount).

        Raises:
            ParameterError: a step without invertibility margin (the warp is not a diffeomorphism).
        """
        if np.any(~(self.step_margins() > 0)):
            raise ParameterError("this warp has a step without invertibility margin: it cannot be inverted")
        z = np.array(np.atleast_2d(y), dtype=np.float64)
        if len(z) <= _FEW_STATES and self.n_steps:
            x = self._functions.inverse(z.T)[0].T
            # The fixed iterations reach rounding except for steps near the margin floor: a state
            # that does not map back onto y is inverted again by the iteration that runs to convergence.
            missed = np.abs(self._functions.value(x.T)[0].T - z).max(axis=1) > 1e-12 * (1.0 + np.abs(z).max(axis=1))
            if np.any(missed):
                x[missed] = self._converged_inverse(z[missed])
            return x
        return self._converged_inverse(z)

    def _converged_inverse(self, z: np.ndarray) -> np.ndarray:
        for c, v, rho in zip(self.centres[::-1], self.vectors[::-1], self.radii[::-1], strict=True):
            z = z - _step_amount(z, c, v, rho)[..., None] * v
        return z

    @functools.cached_property
    def _functions(self) -> _Functions:
        return _Functions.of(self)

    def casadi_functions(self) -> tuple[ca.Function, ca.Function]:
        """``phi`` with its Jacobian and ``phi^-1``, CasADi functions of one state (a column of d).

        ``z -> (phi(z), vec(J_phi(z)))`` (the Jacobian's columns stacked) and ``w -> phi^-1(w)``
        (:data:`_INVERSE_ITERATIONS` safeguarded Newton iterations per step): what a few states
        are evaluated with here, and what the C export (:mod:`cdsp.export.symbolic`) writes.
        """
        return self._functions.forward.function, self._functions.inverse.function

    def to_dict(self) -> dict[str, Any]:
        return {"centres": self.centres.tolist(), "vectors": self.vectors.tolist(), "radii": self.radii.tolist()}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], dim: int) -> GaussianWarp:
        """Inverse of :meth:`to_dict` for a warp of dimension ``dim`` (an empty list of steps is the identity)."""
        centres, vectors = np.asarray(data["centres"], dtype=np.float64), np.asarray(data["vectors"], dtype=np.float64)
        radii = np.asarray(data["radii"], dtype=np.float64)
        if radii.size == 0 and centres.size == 0 and vectors.size == 0:
            return cls.identity(dim)
        if centres.ndim != 2 or centres.shape[1] != dim:
            raise ParameterError(f"warp centres must have shape (m, {dim}), got {centres.shape}")
        return cls(centres, vectors, radii)


@dataclasses.dataclass(frozen=True)
class _Functions:
    """The warp's CasADi functions for a few states, evaluated column-wise on (d, n) arrays (built once per warp).

    A rollout step or a control tick evaluates the warp at one or a few states: NumPy's per-call
    overhead on such small arrays is paid per step and operation, CasADi's once per call.
    """

    forward: _Batched
    inverse: _Batched
    value: _Batched  # phi alone, without its Jacobian: the inverse's check, at a third of forward's cost

    @classmethod
    def of(cls, warp: GaussianWarp) -> _Functions:
        """Each function a fold of one step's function over the warp's steps, expanded to one SX graph.

        Written step by step in Python, the graph of a 100-step warp took 0.6 s to build (the
        inverse's Newton iterations are 30,000 operations), paid by a fit's last check or by the
        first control tick after loading a model; the fold builds the same graph in CasADi itself in
        about 30 ms, with the same operations and the same evaluation cost. Each step's constants
        (``rho^2``, ``2 / rho^2``, ``|v|^2``) are computed here, in Python, as the step-by-step graph
        had them: folded inside CasADi they would round differently in the last bit (CasADi squares
        by ``r * r``, Python by ``pow``), and the values are bitwise those of that graph.
        """
        d, n = warp.dim, warp.n_steps
        z = ca.MX.sym("z", d)
        if n == 0:  # the identity
            value, jacobian, inverse, value_alone = z, ca.vec(ca.MX.eye(d)), z, z
        else:
            forward_step, value_step, inverse_step = _step_functions(d)
            rho2 = np.array([float(rho) ** 2 for rho in warp.radii])  # Python's pow, as the old graph's constants
            vv = np.array([float(v @ v) for v in warp.vectors])
            ahead = [ca.DM(a) for a in (warp.centres.T, warp.vectors.T, rho2[None], -2.0 / rho2[None])]  # a column a step
            back = [ca.DM(a) for a in (warp.centres[::-1].T, warp.vectors[::-1].T, rho2[None, ::-1], 2.0 / rho2[None, ::-1],
                                       vv[None, ::-1])]  # fmt: skip
            with_jacobian = forward_step.fold(n)(ca.vertcat(z, ca.vec(ca.DM.eye(d))), *ahead)
            value, jacobian = with_jacobian[:d], with_jacobian[d:]
            inverse = inverse_step.fold(n)(z, *back)
            value_alone = value_step.fold(n)(z, *ahead)
        # column-wise maps over a batch of states ("serial": one thread, as every fit runs)
        return cls(_Batched(ca.Function("phi", [z], [value, jacobian]).expand()),
                   _Batched(ca.Function("phi_inverse", [z], [inverse]).expand()),
                   _Batched(ca.Function("phi_value", [z], [value_alone]).expand()))


def _step_functions(d: int) -> tuple[ca.Function, ca.Function, ca.Function]:
    """One warp step ``y -> y + exp(-|y - c|^2 / rho^2) v`` of centre c, translation v and radius rho, as SX functions.

    ``(y; vec J), c, v, rho^2, -2 / rho^2 -> (y'; vec J')`` (the Jacobian carried along:
    ``J' = (I + v grad^T) J``), ``y, c, v, rho^2, -2 / rho^2 -> y'``, and the step's inverse
    ``y', c, v, rho^2, 2 / rho^2, |v|^2 -> y`` by :func:`_symbolic_step_amount`. Built for each warp.
    """
    y, jac = ca.SX.sym("y", d), ca.SX.sym("jac", d, d)
    c, v, rho2, vv = ca.SX.sym("c", d), ca.SX.sym("v", d), ca.SX.sym("rho2"), ca.SX.sym("vv")
    minus_two_over_rho2, two_over_rho2 = ca.SX.sym("minus_two_over_rho2"), ca.SX.sym("two_over_rho2")
    diff = y - c
    k = ca.exp(-ca.dot(diff, diff) / rho2)
    grad = minus_two_over_rho2 * k * diff
    moved = ca.vertcat(y + k * v, ca.vec(jac + ca.mtimes(v, ca.mtimes(grad.T, jac))))
    return (ca.Function("phi_step", [ca.vertcat(y, ca.vec(jac)), c, v, rho2, minus_two_over_rho2], [moved]),
            ca.Function("phi_value_step", [y, c, v, rho2, minus_two_over_rho2], [y + k * v]),
            ca.Function("phi_inverse_step", [y, c, v, rho2, two_over_rho2, vv],
                        [y - _symbolic_step_amount(y, c, v, rho2, two_over_rho2, vv) * v]))


class _Batched:
    """A CasADi function of one state (a column), called on a (d, n) matrix of n states.

    Batches go through maps of ``function`` over a power-of-two number of columns (cached, at most
    :data:`_FEW_STATES`), the last one padded with copies of a state: CasADi would otherwise build a
    new map at every call of another width.
    """

    def __init__(self, function: ca.Function) -> None:
        self._function = function
        self._maps: dict[int, ca.Function] = {}

    @property
    def function(self) -> ca.Function:
        """The function of one state."""
        return self._function

    def __call__(self, columns: np.ndarray) -> list[np.ndarray]:
        n = columns.shape[1]
        outputs: list[list[np.ndarray]] = [[] for _ in range(self._function.n_out())]
        for start in range(0, n, _FEW_STATES):
            chunk = columns[:, start:start + _FEW_STATES]
            width = 1 << max(0, int(np.ceil(np.log2(chunk.shape[1]))))
            padded = chunk if width == chunk.shape[1] else np.pad(chunk, ((0, 0), (0, width - chunk.shape[1])), mode="edge")
            if width not in self._maps:
                self._maps[width] = self._function.map(width, "serial")
            values = self._maps[width](padded)
            values = values if isinstance(values, (list, tuple)) else [values]  # one output comes bare
            for out, value in zip(outputs, values, strict=True):
                out.append(np.asarray(value)[:, : chunk.shape[1]])
        return [np.concatenate(out, axis=1) for out in outputs]


def _step_amount(y: np.ndarray, c: np.ndarray, v: np.ndarray, rho: float) -> np.ndarray:
    """The ``s`` in [0, 1] with ``s = exp(-|y - s v - c|^2 / rho^2)``, for states y of shape (n, d).

    ``g(s) = s - k(y - s v)`` is increasing (``g' = 1 + grad k . v >= margin > 0``), negative at 0
    and non-negative at 1: a Newton step that leaves the bracket is replaced by bisection. It stops
    when no state's amount changes any more.
    """
    a = y - c
    aa = np.sum(a * a, axis=-1)
    amount = np.exp(-aa / rho**2)  # the amount at y itself: a good start
    # Only states whose amount is not yet settled are iterated: at |y - c| >= FAR rho (with |v| <
    # rho / SLOPE) the root differs from the start by a relative 1e-19, and a state leaves the set
    # once its iterate stops changing (most in a few Newton steps, a few after bisection).
    live = np.flatnonzero(aa < (_FAR * rho) ** 2)
    a, aa, s = a[live], aa[live], amount[live]
    av, vv = a @ v, float(v @ v)
    low, high = np.zeros(aa.shape), np.ones(aa.shape)
    for _ in range(_MAX_INVERSE_ITERATIONS):
        if not live.size:
            break
        k = np.exp(-(aa - 2.0 * s * av + s * s * vv) / rho**2)
        g = s - k
        low, high = np.where(g < 0, s, low), np.where(g >= 0, s, high)
        newton = s - g / (1.0 + k * (2.0 / rho**2) * (s * vv - av))
        step = np.where((newton >= low) & (newton <= high), newton, 0.5 * (low + high))
        amount[live] = step
        moving = np.abs(step - s) > 4e-16
        live, aa, av, low, high, s = live[moving], aa[moving], av[moving], low[moving], high[moving], step[moving]
    return amount


def _symbolic_step_amount(y: ca.SX, c: ca.SX, v: ca.SX, rho2: ca.SX, twice_over_rho2: ca.SX, vv: ca.SX) -> ca.SX:
    """:func:`_step_amount` for one symbolic state and step (``rho^2``, ``2 / rho^2`` and ``|v|^2`` given), with a
    fixed :data:`_INVERSE_ITERATIONS` iterations.

    They reach rounding for the margins the certificate accepts (tests/data/test_warp.py checks
    ``phi(phi^-1(y)) = y`` and agreement with :func:`_step_amount`).
    """
    a = y - c
    av, aa = ca.dot(a, v), ca.dot(a, a)
    low, high = ca.SX(0.0), ca.SX(1.0)
    s = ca.exp(-aa / rho2)  # the amount at y itself: a good start
    for _ in range(_INVERSE_ITERATIONS):
        k = ca.exp(-(aa - 2.0 * s * av + s * s * vv) / rho2)
        g = s - k
        low, high = ca.if_else(g < 0, s, low), ca.if_else(g >= 0, s, high)
        newton = s - g / (1.0 + k * twice_over_rho2 * (s * vv - av))
        s = ca.if_else(ca.logic_and(newton >= low, newton <= high), newton, 0.5 * (low + high))
    return s
