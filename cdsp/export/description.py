"""What the generated header says about the model: units, frames, the goal, the certificate, the file hash.

:func:`describe` writes the documentation block at the top of the generated ``NAME.h`` as
plain lines (the code generator wraps them in a C comment). The certificate part is taken
from the primitive's certificate objects (:mod:`cdsp.certificates`): the metric and rate
of a :class:`~cdsp.certificates.constant_metric.ConstantMetricCertificate`, the region, its
level and the dense check of a :class:`~cdsp.certificates.pointwise.PointwiseCertificate`,
each part of a :class:`~cdsp.certificates.product.ProductCertificate`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdsp.certificates.constant_metric import ConstantMetricCertificate
from cdsp.certificates.pointwise import PointwiseCertificate
from cdsp.certificates.warp import MIN_STEP_MARGIN
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.primitives.pose import PosePrimitive
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.state_dependent import StateDependentPrimitive
from cdsp.primitives.warped import WarpedPrimitive


def number(value: float) -> str:
    """A float as C and Python read it back exactly (``repr``; ``1.0`` rather than ``1``)."""
    text = repr(float(value))
    return text if any(c in text for c in ".eEn") else text + ".0"


def numbers(values: Any) -> str:
    """``{a, b, ...}`` of a vector, or ``{{..}, {..}}`` of a matrix, exactly."""
    array = np.asarray(values, dtype=np.float64)
    if array.ndim == 1:
        return "{" + ", ".join(number(v) for v in array) + "}"
    return "{" + ", ".join(numbers(row) for row in array) + "}"


def _field_lines(field: PositionPrimitive, what: str, units: str, functions: str | None) -> list[str]:
    """The field's form, scales and certificate, for a position field (or an orientation's tangent field).

    ``functions``: the prefix of its generated Lyapunov and region functions (``"NAME_"``,
    ``"NAME_position_"``), or None when it has none (an orientation's tangent field).
    """
    if isinstance(field, WarpedPrimitive):
        return _warped_lines(field, what, units, functions)
    lines = [
        f"{what}: method {field.method!r}, d = {field.dim}, K = {field.n_components} Gaussian components:",
        "  f(x) = (sum_k h_k(z) (A_k z + b_k)) L / T,  z = (x - goal) / L,",
        "  h_k(z) = pi_k N(z; mu_k, Sigma_k) / sum_j pi_j N(z; mu_j, Sigma_j)",
        f"  L = {number(field.length_scale)} [{units}] (length scale), T = {number(field.time_scale)} s (time scale)",
        f"  explicit-Euler step limit {number(field.euler_dt_limit)} s: cdsp's rollouts split a step dt into",
        "  n = ceil(dt / limit) equal sub-steps (under the limit every step of a certified constant-metric",
        "  field shrinks |x - goal|_M); NAME_rollout.c does the same",
    ]
    certificate = field.certificate
    if certificate is None:
        lines += [
            "  certificate: NONE. This model is not certified (method " + repr(field.method) + "): nothing",
            "  guarantees that it converges to its goal. It was exported because it was asked for explicitly.",
        ]
    elif isinstance(certificate, ConstantMetricCertificate):
        lines += [
            f"  certificate: {certificate.kind}, checked by cdsp when the model was fitted and again when it",
            "  was loaded for this export:",
            f"    M (metric on z, symmetric positive definite) = {numbers(certificate.metric)}",
            (f"    gamma = {number(certificate.gamma)} (rate in scaled time t / T); rate = gamma / T = "
             f"{number(certificate.gamma / field.time_scale)} 1/s"),
            (f"    A_k^T M + M A_k + gamma M < 0 for every k: largest eigenvalue {certificate.lmi_max_eig:.6g}"
             f" (required below -{certificate.tolerance:.3g})"),
            "    so from every start |x(t) - goal|_M <= exp(-rate t / 2) |x(0) - goal|_M, for any goal"
            + (f" ({functions}lyapunov gives V = |x - goal|_M^2 [{units}^2])." if functions else "."),
            "    conditions checked: " + "; ".join(certificate.conditions),
        ]
    elif isinstance(certificate, PointwiseCertificate):
        region = field.certified_region if isinstance(field, StateDependentPrimitive) else None
        if region is not None and region.is_global:
            lines += [
                f"  certificate: {certificate.kind} with every M_j one constant metric M, checked by cdsp when the",
                "  model was fitted and again when it was loaded for this export:",
                (f"    A_k^T M + M A_k + gamma M < 0 for every k, gamma = {number(certificate.gamma)} (scaled time); "
                 f"rate = gamma / T = {number(certificate.gamma / field.time_scale)} 1/s"),
                f"    largest eigenvalue {certificate.margin:.6g}",
                "    certified region: global (every state converges to the goal);",
                f"    {functions}region reports 1.0 for every state.",
                "    conditions checked: " + "; ".join(certificate.conditions),
            ]
            return lines
        lines += [
            f"  certificate: {certificate.kind} on a region, checked by cdsp when the model was fitted and",
            "  again (the dense re-verification) when it was loaded for this export:",
            (f"    M(z) = sum_j w_j(z) M_j with {len(field.metrics)} matrices M_j, gamma = {number(certificate.gamma)}"
             f" (scaled time); rate = gamma / T = {number(certificate.gamma / field.time_scale)} 1/s"),
            ("    J^T M + M J + Mdot + gamma M < 0 at every state of a regular grid of "
             f"{certificate.per_axis}^{field.dim} cells over the box:"),
            (f"    largest eigenvalue {certificate.margin:.6g}; with a Lipschitz estimate over half a cell "
             f"{certificate.lipschitz_margin:.6g} (an estimate, not a bound)"),
        ]
        if region is not None:
            lower, upper = region.box.lower - region.goal, region.box.upper - region.goal
            lines += [
                "    certified region (moves with the goal): x - goal in the box",
                f"      lower {numbers(lower)}, upper {numbers(upper)} [{units}]",
                f"      and V(x) = (x - goal)^T M(z) (x - goal) <= level = {number(certificate.level)} [{units}^2]",
                "    inside it V decays like exp(-rate t) and the state converges; outside it there is NO",
                f"    guarantee: {functions}region tells whether a state is inside.",
            ]
        lines.append("    conditions checked: " + "; ".join(certificate.conditions))
    return lines


def _warped_lines(field: WarpedPrimitive, what: str, units: str, functions: str | None) -> list[str]:
    """A ``cdsp-warp`` field: the warp, the latent field and the certificate of both (:mod:`cdsp.certificates.warp`)."""
    certificate, latent, warp = field.certificate, field.latent, field.warp
    c = latent.certificate
    lines = [
        f"{what}: method 'cdsp-warp', d = {field.dim}: a constant-metric field in learned coordinates:",
        "  f(x) = J_phi(z)^-1 f_latent(y),  z = (x - goal) / L,  y = goal + L (phi(z) - phi(0)),",
        f"  phi = step_m o ... o step_1 with m = {warp.n_steps} steps step_i(z) = z + exp(-|z - c_i|^2 / rho_i^2) v_i",
        "  (the centres c_i, translations v_i and radii rho_i are constants of the generated code),",
        f"  f_latent(y) = (sum_k h_k(u) (A_k u + b_k)) L / T,  u = (y - goal) / L, K = {latent.n_components} Gaussian components",
        f"  L = {number(field.length_scale)} [{units}] (length scale), T = {number(field.time_scale)} s (time scale)",
        f"  explicit-Euler step limit {number(field.euler_dt_limit)} s, of the latent field: cdsp's rollouts take their",
        "  Euler steps on y (n = ceil(dt / limit) equal sub-steps, each shrinking |y - goal|_M) and map the states",
        "  back to x by phi^-1; NAME_rollout.c does the same" + (f" ({functions}latent, {functions}latent_velocity, "
                                                                  f"{functions}state)." if functions else "."),
        f"  certificate: {certificate.kind}, checked by cdsp when the model was fitted and again when it was",
        "  loaded for this export:",
        (f"    every warp step's invertibility margin 1 - |v_i| sqrt(2) exp(-1/2) / rho_i is at least "
         f"{MIN_STEP_MARGIN:g}: the least is {certificate.warp_margin:.6g}"),
        f"    (over the {warp.n_steps} steps), so phi is a diffeomorphism of R^{field.dim} (one-to-one, onto, invertible Jacobian);",
        f"    the latent field: M (metric on u, symmetric positive definite) = {numbers(c.metric)}",
        (f"    gamma = {number(c.gamma)} (rate in scaled time t / T); rate = gamma / T = "
         f"{number(c.gamma / field.time_scale)} 1/s"),
        (f"    A_k^T M + M A_k + gamma M < 0 for every k: largest eigenvalue {c.lmi_max_eig:.6g}"
         f" (required below -{c.tolerance:.3g})"),
        "    so from every start |y(t) - goal|_M <= exp(-rate t / 2) |y(0) - goal|_M, for any goal, and x(t) reaches",
        "    the goal" + (f" ({functions}lyapunov gives V = |y - goal|_M^2 [{units}^2])." if functions else "."),
        "    conditions checked: " + "; ".join(certificate.conditions),
    ]
    return lines


def describe(primitive: Any, *, name: str, model_file: str, model_sha256: str, versions: dict[str, str]) -> list[str]:
    """The header's documentation lines (``NAME`` stands for the export's prefix)."""
    lines = [
        f"{name}.h: the learned field of a cdsp primitive as plain C (no CasADi runtime, only <math.h>).",
        "",
        f"Generated by cdsp {versions['cdsp']} ('cdsp export ... --to c') with CasADi {versions['casadi']} code generation.",
        f"Model file: {model_file}, SHA-256 {model_sha256}",
        "(a copy of it lies beside this header; cdsp checks its certificate again when it loads it).",
        "",
        "Conventions: every array is a C array of double; a matrix is row-major; a quaternion is",
        "(w, x, y, z), scalar first, unit; every function returns 0 on success. The goal is an input",
        "of every function, a run-time parameter: changing it needs no new code. A changed goal",
        "translates a position field and turns an orientation field (the learned field is kept, and",
        "so is its certificate, which lives in goal-centred coordinates). Functions are reentrant",
        "(no state, their work arrays on the stack).",
        "",
    ]
    units = "data units"
    if isinstance(primitive, PosePrimitive):
        lines += [
            "Kind: pose (a position primitive and an orientation primitive side by side; each contracts alone).",
            "Units and frames: positions in the units of the demonstrations (metres for cdsp's robot demos),",
            "in the frame they were recorded in (the robot's base frame for the demos); velocities per second;",
            "angular velocities in rad/s in that same (world) frame, qdot = 0.5 (0, omega) q.",
            f"Learned goal: position {numbers(primitive.goal_position)}, quaternion {numbers(primitive.goal_quaternion)}",
            "",
        ]
        lines += _field_lines(primitive.position, "Position part", units, "NAME_position_")
        lines += [""] + _orientation_lines(primitive.orientation)
    elif isinstance(primitive, OrientationPrimitive):
        lines += [
            "Kind: orientation.",
            f"Learned goal: quaternion {numbers(primitive.goal)}",
            "",
            *_orientation_lines(primitive),
        ]
    else:
        sd = isinstance(primitive, StateDependentPrimitive)
        kinds = {True: "position-sd (a position field certified by a state-dependent metric on a region)",
                 False: "position"}  # fmt: skip
        kind = ("position-warp (a position field certified by a constant metric in learned, warped coordinates)"
                if isinstance(primitive, WarpedPrimitive) else kinds[sd])  # fmt: skip
        lines += [
            f"Kind: {kind}.",
            "Units and frames: states in the units of the demonstrations the model was learned from (mm for",
            "the LASA handwriting, metres for cdsp's robot demos), in the frame they were recorded in;",
            "velocities in those units per second.",
            f"Learned goal: {numbers(primitive.goal)}",
            "",
            *_field_lines(primitive, "Field", units, "NAME_"),
        ]
    lines += _time_law_lines(primitive)
    return [line.replace("NAME", name) for line in lines]


def _orientation_lines(orientation: OrientationPrimitive) -> list[str]:
    return [
        "Orientation: the state is the rotation vector e = 2 log(conj(goal_q) q) [rad] (the rotation from the",
        "goal to q, in the goal's frame, on the shortest arc); the learned field edot = f(e) has its",
        "equilibrium at e = 0 (q = goal_q). The robot is asked the world-frame angular velocity",
        "omega = R(goal_q) J(e) f(e) [rad/s] (J: the SO(3) left Jacobian), under which q = goal_q exp(e / 2)",
        "moves as e does. Rolled out on the quaternion by the exponential map, q <- exp(omega h / 2) q,",
        "renormalised, it stays unit.",
        *_field_lines(orientation.field, "Orientation field (on e, in rad and s; x stands for e, goal for e = 0)", "rad",
                      None),
    ]


def _time_law_lines(primitive: Any) -> list[str]:
    parts = [primitive.position, primitive.orientation] if isinstance(primitive, PosePrimitive) else [primitive]
    if all(getattr(part, "time_law", None) is None for part in parts):
        return []
    return [
        "",
        "Timing: in Python, this model's rollouts follow a learned time law (the demonstrations' speed along",
        "the field's paths). The exported functions are the fields themselves (cdsp's twist, untimed);",
        "NAME_rollout.c rolls out the field at its own speed; cdsp play --compiled runs the law in Python around them.",
    ]
