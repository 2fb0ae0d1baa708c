# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Position primitives with a contraction certificate
#
# This tutorial takes a motion from the LASA handwriting data set, learns a
# contracting dynamical-system primitive (CDSP) from its seven demonstrations, and then
# checks what the model promises:
#
# 1. load the demonstrations and look at them;
# 2. fit a primitive (EM, then IPOPT under contraction constraints);
# 3. read the certificate (`lmi_max_eig`, the metric `M`, the rate) and check it yourself;
# 4. reproduce the demonstrations and score the reproductions (SEA, DTW);
# 5. compare with `method="seds"` (the metric fixed to the identity);
# 6. push the motion and move its goal during playback, and plot the field;
# 7. save the model and load it back.
#
# Units throughout: positions in mm, time in s, velocities in mm/s (LASA's units).
# The notebook is generated from `notebooks/01_position_primitives.py` (jupytext) and
# executed by `tests/test_notebooks.py`: every claim below is an `assert`.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import cdsp
from cdsp.certificates.contraction import (
    lmi_matrices,
    lmi_max_eigenvalue,
    metric_condition_number,
)
from cdsp.datasets.lasa import LASA_SHAPES, load_lasa
from cdsp.metrics import dtw_distance, swept_error_area, velocity_rmse

print("cdsp", cdsp.__version__)

# %% [markdown]
# ## 1. The demonstrations
#
# `load_lasa(name)` returns seven `cdsp.Demonstration` objects (positions `x` (1000, 2),
# velocities `xdot`, times `t`, and the goal, here the origin). The shapes available are
# in `LASA_SHAPES`.

# %%
SHAPE = "Sshape"
assert SHAPE in LASA_SHAPES
demos = load_lasa(SHAPE)
for demo in demos:
    print(demo)
goal = demos[0].goal

# %%
fig, (ax_path, ax_speed) = plt.subplots(1, 2, figsize=(11, 4.5))
for demo in demos:
    ax_path.plot(demo.x[:, 0], demo.x[:, 1], "k-", lw=1)
    ax_path.plot(*demo.start, "ko", ms=4)
    ax_speed.plot(demo.t, np.linalg.norm(demo.xdot, axis=1), lw=1)
ax_path.plot(*goal, "g*", ms=14, label="goal")
ax_path.set(title=f"LASA {SHAPE}: 7 demonstrations", xlabel="x1 [mm]", ylabel="x2 [mm]", aspect="equal")
ax_path.legend()
ax_speed.set(title="speed", xlabel="t [s]", ylabel="|xdot| [mm/s]")
fig.tight_layout()

# %% [markdown]
# ## 2. Fitting a primitive
#
# `cdsp.fit` learns `xdot = f(x) = sum_k h_k(x) A_k (x - x*)`, a Gaussian mixture
# regression whose equilibrium is the goal `x*`, under the constraints
#
# $$A_k^\top M + M A_k + \gamma M \preceq 0 \qquad k = 1..K$$
#
# for one learned symmetric positive definite metric `M`. By default it tries
# K in (6, 8, 10) and keeps the candidate whose reproductions of the training
# demonstrations sweep the least error area; `verbose=True` prints each stage to stderr.

# %%
primitive = cdsp.fit(demos, method="cdsp", verbose=True)
print(primitive)
print("selected:", primitive.info["selected"], "| solver status:", primitive.info["solver_status"],
      f"| fit {primitive.info['fit_s']:.2f} s")

# %% [markdown]
# ## 3. The certificate
#
# Three numbers make the guarantee:
#
# - `certified_margin`: the largest eigenvalue of `A_k^T M + M A_k + gamma M` over all k.
#   Negative means every inequality holds. The fit enforces them with a small margin
#   (`<= -1e-4 I`), so a value of about `-1e-4` means the constraint is active, as it
#   usually is at the optimum.
# - `metric`: the matrix `M` of the distance `|e|_M = sqrt(e^T M e)`.
# - `rate`: the contraction rate in 1/s, `gamma / T`, where `gamma` is the rate in time
#   scaled by the demonstrations' mean duration `T` (`time_scale`).

# %%
worst = primitive.certified_margin
M = primitive.metric
print(f"certified_margin = {worst:.3g}")
print("M =\n", M)
print(f"eigenvalues of M: {np.linalg.eigvalsh(M)}, cond(M) = {metric_condition_number(M):.3g}")
print(f"gamma = {primitive.gamma} (scaled time), T = {primitive.time_scale:.3f} s, "
      f"rate = {primitive.rate:.4f} 1/s")
assert worst < 0
assert np.all(np.linalg.eigvalsh(M) > 0)
assert np.isclose(primitive.rate, primitive.gamma / primitive.time_scale)

# %% [markdown]
# ### What it guarantees
#
# Because every `h_k(x) >= 0` and they sum to one, the K inequalities give, for the
# *virtual system* `ydot = sum_k h_k(x) A_k (y - x*)`, a Jacobian `J(x) = sum_k h_k(x) A_k`
# with `J^T M + M J <= -gamma M` everywhere. Both `y = x(t)` and `y = x*` solve the
# virtual system, so from **every** start
#
# $$|x(t) - x^*|_M \le e^{-\mathrm{rate}\, t / 2}\, |x(0) - x^*|_M .$$
#
# This is *partial* contraction: it says every trajectory converges exponentially to the
# goal, with the Lyapunov function `(x - x*)^T M (x - x*)`. It does **not** say that the
# full field `f` is contracting (any two trajectories approach each other): the full
# Jacobian also contains the gradients of `h_k`, and it is not contracting on LASA, as a
# cell below shows.
#
# ### Checking the certificate yourself
#
# The matrices `A_k` are stored in the goal-centred, scaled coordinates the model was fitted
# in (`z = (x - x*) / L`, `tau = t / T`), the same units as `gamma`.

# %%
a, gamma = primitive.a, primitive.gamma
mine = max(np.linalg.eigvalsh(a_k.T @ M + M @ a_k + gamma * M).max() for a_k in a)
library = lmi_max_eigenvalue(a, M, gamma)
per_component = np.linalg.eigvalsh(lmi_matrices(a, M, gamma)).max(axis=1)
print("largest eigenvalue per component:", per_component)
assert np.isclose(mine, library) and np.isclose(library, worst)
assert np.all(per_component < 0)

# The same inequalities in physical units: A_k / T [1/s] with the rate in 1/s. The sign
# does not depend on the units; only the scale changes (by 1 / T).
physical = lmi_max_eigenvalue(a / primitive.time_scale, M, primitive.rate)
assert np.isclose(physical, worst / primitive.time_scale)

# %% [markdown]
# The bound on a rollout: the M-distance to the goal must stay under
# `exp(-rate t / 2) |x(0) - x*|_M`. Rollouts are explicit Euler, which matches the
# continuous-time bound up to O(dt^2) per step, hence the relative slack of 1e-3.

# %%
def m_distance(x, goal, metric=M):
    """|x - goal|_M for states x of shape (n, d)."""
    e = np.atleast_2d(x) - goal
    return np.sqrt(np.einsum("ni,ij,nj->n", e, metric, e))


x0 = demos[0].start
run = primitive.rollout(x0, demos[0].mean_dt, n_steps=5 * (demos[0].n_samples - 1))
v = m_distance(run.x, goal)
bound = np.exp(-primitive.rate * run.t / 2) * v[0]
assert np.all(v <= bound * (1 + 1e-3))
assert np.all(np.diff(v) <= 1e-12 * v[0])  # the Lyapunov function never increases
euclid = np.linalg.norm(run.x - goal, axis=1)
print(f"|x - x*|_M went from {v[0]:.3g} to {v[-1]:.3g} in {run.t[-1]:.1f} s (bound {bound[-1]:.3g}); "
      f"the Euclidean distance peaked at {euclid.max() / euclid[0]:.3f} x its start value")

fig, ax = plt.subplots(figsize=(6, 4))
ax.semilogy(run.t, v, label="|x(t) - x*|_M")
ax.semilogy(run.t, bound, "--", label="exp(-rate t / 2) |x(0) - x*|_M")
ax.set(xlabel="t [s]", ylabel="[mm]", title="the certificate's bound on one rollout", ylim=(1e-12, None))
ax.legend()
fig.tight_layout()

# %% [markdown]
# The full field is another matter. Its Jacobian, by finite differences at random points
# of the demonstrations' bounding box, fails `J^T M + M J < 0` at many of them: the model
# is partially contracting (towards the goal), not contracting as a whole.

# %%
all_x = np.vstack([demo.x for demo in demos])
rng = np.random.default_rng(0)
points = rng.uniform(all_x.min(axis=0), all_x.max(axis=0), size=(2000, 2))
step = 1e-4 * primitive.length_scale
jac = np.stack(
    [(primitive.velocity(points + step * e) - primitive.velocity(points - step * e)) / (2 * step) for e in np.eye(2)],
    axis=2,
)
full = np.linalg.eigvalsh(np.transpose(jac, (0, 2, 1)) @ M + M @ jac).max(axis=1)
print(f"full-field J^T M + M J is not negative definite at {np.mean(full >= 0):.0%} of {len(points)} points")
assert np.any(full >= 0)  # so never call the full field contracting

# %% [markdown]
# ## 4. Reproducing the demonstrations
#
# The benchmark protocol: from each demonstration's start, explicit Euler at that
# demonstration's mean time step for as many samples as it has, then
#
# - SEA, the swept error area between demonstration and reproduction [mm^2];
# - DTW distance on every 10th sample [mm];
# - vRMSE, the velocity error of `f` at the demonstrated positions [mm/s].
#
# Each reproduction is also continued to five times its length, and must then end within
# 0.1 mm of the goal.

# %%
def reproduce(model, demos):
    """Time-aligned reproductions, their SEA and DTW, and the vRMSE of ``model``."""
    repros, seas, dtws = [], [], []
    for demo in demos:
        n = demo.n_samples
        long_run = model.rollout(demo.start, demo.mean_dt, n_steps=5 * (n - 1), tol=0.1)
        assert long_run.converged, f"{demo.label}: ended {long_run.final_distance:.3g} mm from the goal"
        repro = long_run.x[:n]
        repros.append(repro)
        seas.append(swept_error_area(demo.x, repro))
        dtws.append(dtw_distance(demo.x, repro))
    x = np.vstack([demo.x for demo in demos])
    xdot = np.vstack([demo.xdot for demo in demos])
    return repros, np.array(seas), np.array(dtws), velocity_rmse(model.velocity(x), xdot)


repros, seas, dtws, vrmse = reproduce(primitive, demos)
print("SEA per demonstration [mm^2]:", seas.round(1))
print("DTW per demonstration [mm]:  ", dtws.round(1))
print(f"cdsp: mean SEA {seas.mean():.1f} mm^2, mean DTW {dtws.mean():.1f} mm, vRMSE {vrmse:.2f} mm/s")
assert np.all(np.isfinite(seas)) and np.all(np.isfinite(dtws))

# %% [markdown]
# ## 5. Compared with SEDS (M = I)
#
# `method="seds"` solves the same problem with the metric fixed to the identity, i.e.
# `A_k + A_k^T <= -gamma I`: the Euclidean distance to the goal must shrink monotonically.
# That is also certified, but it cannot follow a motion that first moves away from the
# goal, and it usually reproduces curved motions less well.

# %%
seds = cdsp.fit(demos, method="seds")
assert np.array_equal(seds.metric, np.eye(2)) and seds.certified_margin < 0
seds_repros, seds_seas, seds_dtws, seds_vrmse = reproduce(seds, demos)

print(f"{'method':8} {'K':>3} {'mean SEA':>10} {'mean DTW':>10} {'vRMSE':>8} {'fit':>7}")
for name, model, s, d, vr in (
    ("cdsp", primitive, seas, dtws, vrmse),
    ("seds", seds, seds_seas, seds_dtws, seds_vrmse),
):
    print(f"{name:8} {model.n_components:3d} {s.mean():10.1f} {d.mean():10.1f} {vr:8.2f} {model.info['fit_s']:6.2f}s")

fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharex=True, sharey=True)
for ax, name, rs in ((axes[0], "cdsp", repros), (axes[1], "seds", seds_repros)):
    for demo, r in zip(demos, rs):
        ax.plot(demo.x[:, 0], demo.x[:, 1], "k-", lw=1)
        ax.plot(r[:, 0], r[:, 1], "r-", lw=1)
    ax.plot(*goal, "g*", ms=14)
    ax.set(title=f"{name}: demonstrations (black), reproductions (red)", xlabel="x1 [mm]", aspect="equal")
axes[0].set_ylabel("x2 [mm]")
fig.tight_layout()

# %% [markdown]
# ## 6. Pushes, goal changes and the field
#
# `rollout` takes `pushes={step: displacement}` (added to the state at that step, as if
# someone shoved the arm) and `goal_changes={step: new_goal}` (the field is translated to
# the new goal from that step on). There is no re-planning: the same certified field
# handles both, so after the last event the bound above applies again, from the state and
# goal in force at that moment.

# %%
dt = demos[0].mean_dt
n_steps = 5 * (demos[0].n_samples - 1)
push_step, push = 250, np.array([15.0, -20.0])  # [mm]
change_step, new_goal = 600, np.array([-10.0, 15.0])  # [mm]
tol = 0.1  # [mm]

pushed = primitive.rollout(x0, dt, n_steps, pushes={push_step: push}, tol=tol)
moved = primitive.rollout(x0, dt, n_steps, goal_changes={change_step: new_goal}, tol=tol)

assert pushed.converged and np.linalg.norm(pushed.x[-1] - goal) <= tol
assert moved.converged and np.linalg.norm(moved.x[-1] - new_goal) <= tol
assert np.array_equal(moved.goal[-1], new_goal)
assert np.allclose(pushed.x[push_step] - run.x[push_step], push)  # the push really happened

for result, step, target in ((pushed, push_step, goal), (moved, change_step, new_goal)):
    after = m_distance(result.x[step:], target)
    t_after = result.t[step:] - result.t[step]
    assert np.all(after <= np.exp(-primitive.rate * t_after / 2) * after[0] * (1 + 1e-3))
print(f"after the push: {pushed.final_distance:.2g} mm from the goal; "
      f"after the goal change: {moved.final_distance:.2g} mm from the new goal")

# %% [markdown]
# The streamlines of the learned field over the demonstrations' bounding box (enlarged
# by 20 % per side), with the two rollouts on top.

# %%
def field_grid(model, lo, hi, n=60):
    """Grid coordinates and velocities of ``model`` over the box [lo, hi]."""
    g1, g2 = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n))
    vel = model.velocity(np.column_stack([g1.ravel(), g2.ravel()])).reshape(n, n, 2)
    return g1, g2, vel


lo, hi = all_x.min(axis=0), all_x.max(axis=0)
lo, hi = lo - 0.2 * (hi - lo), hi + 0.2 * (hi - lo)

fig, axes = plt.subplots(1, 2, figsize=(12, 5.5), sharex=True, sharey=True)
for ax, result, model, title in (
    (axes[0], pushed, primitive, f"push of {push.tolist()} mm at step {push_step}"),
    (axes[1], moved, primitive.with_goal(new_goal), f"goal moved to {new_goal.tolist()} at step {change_step}"),
):
    g1, g2, vel = field_grid(model, lo, hi)
    ax.streamplot(g1, g2, vel[..., 0], vel[..., 1], color="0.75", density=1.2, linewidth=0.7)
    for demo in demos:
        ax.plot(demo.x[:, 0], demo.x[:, 1], "k-", lw=0.8, alpha=0.5)
    ax.plot(result.x[:, 0], result.x[:, 1], "r-", lw=1.5, label="rollout")
    ax.plot(*x0, "ro", ms=5)
    ax.plot(*goal, "g*", ms=14, label="original goal")
    ax.set(title=title, xlabel="x1 [mm]", aspect="equal", xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]))
axes[0].annotate("", xy=pushed.x[push_step], xytext=run.x[push_step],
                 arrowprops=dict(arrowstyle="->", color="b", lw=1.5))
axes[1].plot(*new_goal, "m*", ms=14, label="new goal (field shown)")
axes[0].set_ylabel("x2 [mm]")
for ax in axes:
    ax.legend(loc="lower right", fontsize=8)
fig.tight_layout()

# %% [markdown]
# ## 7. Saving and loading
#
# `cdsp.save` writes a versioned JSON file (atomically); `cdsp.load` reads it back and
# re-checks the certificate, refusing a file whose inequalities do not hold. Floats
# round-trip exactly, so the loaded model gives bit-identical velocities.

# %%
with tempfile.TemporaryDirectory() as folder:
    path = cdsp.save(primitive, Path(folder) / f"{SHAPE}.json")
    print(f"{path.name}: {path.stat().st_size / 1024:.1f} KiB")
    loaded = cdsp.load(path)

g1, g2, _ = field_grid(primitive, lo, hi, n=20)
probe = np.column_stack([g1.ravel(), g2.ravel()])
assert np.array_equal(loaded.velocity(probe), primitive.velocity(probe))
assert np.array_equal(loaded.metric, primitive.metric) and loaded.rate == primitive.rate
assert loaded.certified_margin == primitive.certified_margin < 0
print(loaded)
