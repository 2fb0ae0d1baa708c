"""The functions an export generates for each primitive kind: their arguments, units and CasADi form.

An :class:`EntryPoint` is one C function of the generated library, e.g. for a position model
``int NAME_velocity(const double *x, const double *goal, double *xdot)``: its arguments (size,
units, whether they change per state or are a run-time parameter such as the goal), its
documentation and the CasADi ``Function`` that the code generator turns into C. Every field
comes with its Jacobian with respect to the state (``NAME_velocity_jacobian``, row-major), and
every function with a batched form over many states (``NAME_velocity_batch``).

What each kind exports (:func:`entry_points`):

- ``position`` (cdsp, seds; gmr only when an uncertified export is asked for): ``velocity``
  and, with a constant metric, ``lyapunov`` (``V = (x - goal)^T M (x - goal)``, the certified
  decreasing distance);
- ``position-sd`` (cdsp-sd): ``velocity``, ``lyapunov`` (with ``M(z)``) and ``region``
  (``V`` and whether the state lies in the certified region);
- ``position-warp`` (cdsp-warp): ``velocity`` (``J_phi^-1 f_latent(y)``), ``lyapunov``
  (``V = |y - goal|_M^2`` in the latent coordinates), ``latent`` (``y`` of ``x``),
  ``latent_velocity`` (the certified latent field, which rollouts integrate) and ``state``
  (``x`` of ``y``, the warp's inverse);
- ``orientation``: ``angular_velocity`` (the world-frame twist ``omega(q)``) and
  ``tangent_velocity`` (``edot = f(e)``, the learned field that rollouts integrate);
- ``pose``: ``twist`` (``v`` and ``omega`` of a gripper pose, the robot's control tick), and
  each part's functions prefixed ``position_`` and ``orientation_``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import casadi as ca

from cdsp.export import symbolic
from cdsp.primitives.orientation import OrientationPrimitive
from cdsp.primitives.pose import PosePrimitive
from cdsp.primitives.position import PositionPrimitive
from cdsp.primitives.state_dependent import StateDependentPrimitive
from cdsp.primitives.warped import WarpedPrimitive


@dataclasses.dataclass(frozen=True)
class Argument:
    """One array argument of a generated function.

    Attributes:
        name: its C name.
        size: number of doubles (a row-major matrix: rows * columns).
        per_state: True for a state (or a result at a state): the batched form takes n of them;
            False for a run-time parameter shared by every state (a goal).
        doc: what it is, with its units and frame.
        shape: (rows, columns) of a matrix, None for a vector.
    """

    name: str
    size: int
    per_state: bool
    doc: str
    shape: tuple[int, int] | None = None


@dataclasses.dataclass(frozen=True)
class CCode:
    """An entry point written in C by hand (around CasADi-generated helpers) rather than generated whole.

    For arithmetic that CasADi's expressions write badly: a loop until convergence (the
    control tick's singular values, ``robots.compiled_tick``) unrolled as an expression would
    be tens of thousands of lines to compile. The function ``@NAME@_cs_<entry>`` follows
    CasADi's calling convention (``arg``, ``res``, ``iw``, ``w``, ``mem``) so that the plain,
    batched and packed wrappers of :mod:`cdsp.export.c_api` call it as any other. ``@NAME@``
    in the texts stands for the export's prefix.

    Attributes:
        declarations: for ``NAME_casadi.h``: its prototype and its ``@NAME@_cs_<entry>_SZ_ARG``,
            ``_SZ_RES``, ``_SZ_IW`` and ``_SZ_W`` macros (the sizes of the arrays it is given).
        definitions: appended to ``NAME_casadi.c`` (plain C99 and ``<math.h>``).
        helpers: ``(suffix, function)``: CasADi functions it calls, generated as ``@NAME@_cs_<suffix>``.
    """

    declarations: str
    definitions: str
    helpers: tuple[tuple[str, ca.Function], ...] = ()


@dataclasses.dataclass(frozen=True)
class EntryPoint:
    """One generated C function (and its batched form).

    Attributes:
        name: the function's name after the export's prefix (``velocity`` -> ``NAME_velocity``).
        inputs: its input arrays, in order.
        outputs: its output arrays, in order (after the inputs in the C signature).
        doc: what it computes.
        function: the CasADi function (dense outputs) the code generator writes as C; None for
            one written by hand (``c_code``).
        c_code: the hand-written C of the entry point (:class:`CCode`), or None (the usual case).
    """

    name: str
    inputs: tuple[Argument, ...]
    outputs: tuple[Argument, ...]
    doc: str
    function: ca.Function | None
    c_code: CCode | None = None

    def to_dict(self) -> dict[str, Any]:
        """The manifest's description of it (names, sizes, per-state flags)."""
        def arguments(items: tuple[Argument, ...]) -> list[dict[str, Any]]:
            return [{"name": a.name, "size": a.size, "per_state": a.per_state,
                     **({} if a.shape is None else {"shape": list(a.shape)})} for a in items]  # fmt: skip

        return {"name": self.name, "inputs": arguments(self.inputs), "outputs": arguments(self.outputs)}


def _entry(name: str, inputs: list[tuple[Argument, ca.SX]], outputs: list[tuple[Argument, ca.SX]], doc: str,
           jacobian_doc: str | None = None) -> list[EntryPoint]:  # fmt: skip
    """The entry point and (with ``jacobian_doc``) its Jacobian in the per-state inputs, both as CasADi functions."""
    symbols = [symbol for _, symbol in inputs]
    values = [ca.densify(value) for _, value in outputs]
    function = ca.Function(name, symbols, values, [a.name for a, _ in inputs], [a.name for a, _ in outputs])
    entries = [EntryPoint(name, tuple(a for a, _ in inputs), tuple(a for a, _ in outputs), doc, function)]
    if jacobian_doc is not None:
        state = ca.vertcat(*[symbol for a, symbol in inputs if a.per_state])
        value = ca.vertcat(*values)
        jacobian = ca.densify(ca.jacobian(value, state))
        rows, columns = jacobian.shape
        # CasADi stores dense matrices by column: the transpose's storage is the row-major matrix.
        output = Argument("jacobian", rows * columns, True, f"row-major {rows} x {columns} matrix: {jacobian_doc}",
                          (rows, columns))  # fmt: skip
        name_jacobian = f"{name}_jacobian"
        function = ca.Function(name_jacobian, symbols, [ca.reshape(jacobian.T, rows * columns, 1)],
                               [a.name for a, _ in inputs], ["jacobian"])  # fmt: skip
        entries.append(EntryPoint(name_jacobian, tuple(a for a, _ in inputs), (output,),
                                  f"the Jacobian of {name}: {jacobian_doc}", function))  # fmt: skip
    return entries


def _position(field: PositionPrimitive, prefix: str = "") -> list[EntryPoint]:
    d = field.dim
    x, goal = ca.SX.sym("x", d), ca.SX.sym("goal", d)
    state = Argument("x", d, True, "the state [data units: those of the demonstrations]")
    target = Argument("goal", d, False, "the goal [data units]; the field is translated to it")
    velocity = Argument("xdot", d, True, "the velocity f(x) [data units / s]")
    entries = _entry(f"{prefix}velocity", [(state, x), (target, goal)], [(velocity, symbolic.position_velocity(field, x, goal))],
                     "the learned field xdot = f(x) towards the goal",
                     f"d xdot_i / d x_j, i, j < {d} [1/s]")  # fmt: skip
    sd = isinstance(field, StateDependentPrimitive)
    if field.certified:
        v = symbolic.generalised_squared_distance(field, x, goal)
        lyapunov = Argument("v", 1, True, "V [data units^2]")
        metric = "M(z) = sum_j w_j(z) M_j" if sd else "the certificate's constant metric M"
        entries += _entry(f"{prefix}lyapunov", [(state, x), (target, goal)], [(lyapunov, v)],
                          f"V = (x - goal)^T M (x - goal) with {metric} (z = (x - goal) / L): the distance the "
                          "certificate proves decreasing along the field")  # fmt: skip
    if sd:
        region = field.certified_region
        v = symbolic.generalised_squared_distance(field, x, goal)
        offset = x - goal
        lower, upper = region.box.lower - region.goal, region.box.upper - region.goal
        inside = ca.SX(1.0)
        if not region.is_global:  # a global region (one constant metric, its LMIs) holds every state
            for i in range(d):
                inside = ca.logic_and(inside, ca.logic_and(offset[i] >= float(lower[i]), offset[i] <= float(upper[i])))
            inside = ca.logic_and(inside, v <= float(region.level))
        result = Argument("v_inside", 2, True, "{V [data units^2], 1.0 if x is in the certified region else 0.0}")
        entries += _entry(f"{prefix}region", [(state, x), (target, goal)], [(result, ca.vertcat(v, ca.if_else(inside, 1.0, 0.0)))],
                          "whether x lies in the certified region: the box (relative to the goal) and V <= level")  # fmt: skip
    return entries


def _warped(field: WarpedPrimitive, prefix: str = "") -> list[EntryPoint]:
    from cdsp.export.warp_inverse import (
        inverse_code,  # it builds a CCode of this module
    )

    d = field.dim
    x, y, goal = ca.SX.sym("x", d), ca.SX.sym("y", d), ca.SX.sym("goal", d)
    state = Argument("x", d, True, "the state [data units: those of the demonstrations]")
    latent = Argument("y", d, True, "the latent coordinates y = goal + L (phi((x - goal) / L) - phi(0)) [data units]")
    target = Argument("goal", d, False, "the goal [data units]; the field is translated to it")
    y_of_x, _ = symbolic.latent_coordinates(field, x, goal)
    return [
        *_entry(f"{prefix}velocity", [(state, x), (target, goal)],
                [(Argument("xdot", d, True, "the velocity f(x) = J_phi(z)^-1 f_latent(y) [data units / s]"),
                  symbolic.warped_velocity(field, x, goal))],
                "the learned field xdot = f(x) towards the goal", f"d xdot_i / d x_j, i, j < {d} [1/s]"),
        *_entry(f"{prefix}lyapunov", [(state, x), (target, goal)],
                [(Argument("v", 1, True, "V [data units^2]"), symbolic.warped_squared_distance(field, x, goal))],
                "V = (y - goal)^T M (y - goal) in the latent coordinates y (M the latent field's constant metric): "
                "the distance the certificate proves decreasing along the field"),
        *_entry(f"{prefix}latent", [(state, x), (target, goal)], [(latent, ca.vertcat(*y_of_x))],
                "the latent coordinates y of x, where the field is the certified latent field (a diffeomorphism, "
                "which the state function inverts)"),
        *_entry(f"{prefix}latent_velocity", [(latent, y), (target, goal)],
                [(Argument("ydot", d, True, "dy/dt = f_latent(y) [data units / s]"),
                  symbolic.position_velocity(field.latent, y, goal))],
                "the certified latent field ydot = f_latent(y): cdsp's rollouts take their Euler steps on y",
                f"d ydot_i / d y_j, i, j < {d} [1/s]"),
        # phi^-1 as a loop that stops when converged (hand-written C: cdsp.export.warp_inverse)
        EntryPoint(f"{prefix}state", (latent, target),
                   (Argument("x", d, True, "the state x = goal + L phi^-1((y - goal) / L + phi(0)) [data units]"),),
                   "the state of latent coordinates y: the warp inverted step by step (safeguarded Newton)", None,
                   inverse_code(field, f"{prefix}state")),
    ]  # fmt: skip


def _orientation(orientation: OrientationPrimitive, prefix: str = "") -> list[EntryPoint]:
    q, goal, e = ca.SX.sym("q", 4), ca.SX.sym("goal_q", 4), ca.SX.sym("e", 3)
    quaternion = Argument("q", 4, True, "the orientation, a unit quaternion (w, x, y, z)")
    target = Argument("goal_q", 4, False, "the goal orientation, a unit quaternion (w, x, y, z)")
    omega = Argument("omega", 3, True, "the angular velocity [rad/s], world frame (qdot = 0.5 (0, omega) q)")
    tangent = Argument("e", 3, True, "the rotation vector e = 2 log(conj(goal_q) q) [rad], in the goal's frame")
    edot = Argument("edot", 3, True, "de/dt = f(e) [rad/s]")
    return [
        *_entry(f"{prefix}angular_velocity", [(quaternion, q), (target, goal)],
                [(omega, symbolic.angular_velocity(orientation, q, goal))],
                "omega = R(goal_q) J(e) f(e): the angular velocity that moves e = 2 log(conj(goal_q) q) along the field",
                "d omega_i / d q_j (the four components of q taken as independent) [rad/s]"),
        *_entry(f"{prefix}tangent_velocity", [(tangent, e)], [(edot, symbolic.tangent_velocity(orientation, e))],
                "the learned field on the tangent space at the goal, edot = f(e) (equilibrium e = 0)",
                "d edot_i / d e_j [1/s]"),
    ]  # fmt: skip


def _pose(pose: PosePrimitive) -> list[EntryPoint]:
    x, q = ca.SX.sym("x", 3), ca.SX.sym("q", 4)
    goal_x, goal_q = ca.SX.sym("goal_x", 3), ca.SX.sym("goal_q", 4)
    v = symbolic.position_velocity(pose.position, x, goal_x)
    omega = symbolic.angular_velocity(pose.orientation, q, goal_q)
    twist = _entry(
        "twist",
        [(Argument("x", 3, True, "the position [data units: those of the demonstrations]"), x),
         (Argument("q", 4, True, "the orientation, a unit quaternion (w, x, y, z)"), q),
         (Argument("goal_x", 3, False, "the goal position [data units]"), goal_x),
         (Argument("goal_q", 4, False, "the goal orientation, a unit quaternion (w, x, y, z)"), goal_q)],
        [(Argument("v", 3, True, "the linear velocity [data units / s]"), v),
         (Argument("omega", 3, True, "the angular velocity [rad/s], world frame"), omega)],
        "the pose's twist (v, omega): each part's field at once (the robot's control tick)",
        "d (v, omega)_i / d (x, q)_j, 6 x 7 [1/s, rad/s]",
    )  # fmt: skip
    return [*twist, *_position(pose.position, "position_"), *_orientation(pose.orientation, "orientation_")]


def entry_points(primitive: Any) -> list[EntryPoint]:
    """The generated functions of a primitive (see the module docstring), in the header's order."""
    if isinstance(primitive, PosePrimitive):
        return _pose(primitive)
    if isinstance(primitive, OrientationPrimitive):
        return _orientation(primitive)
    if isinstance(primitive, WarpedPrimitive):
        return _warped(primitive)
    return _position(primitive)

