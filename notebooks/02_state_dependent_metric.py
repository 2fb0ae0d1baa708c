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
# # A state-dependent contraction metric (`method="cdsp-sd"`)
#
# A constant metric `M` forces `(x - x*)^T M (x - x*)` to shrink all along a motion. Motions
# such as LASA's `Sharpc` swing away from the goal first. `cdsp-sd` learns a metric that
# depends on the state, `M(x) = sum_j w_j(x) M_j` (SPD `M_j`, weights from the mixture), and
# enforces the contraction condition of the virtual system pointwise:
#
#     J(x)^T M(x) + M(x) J(x) + Mdot(x) <= -gamma M(x),   J = sum_k h_k A_k,   Mdot = sum_j (grad w_j . f) M_j
#
# Then `V(x) = (x - x*)^T M(x) (x - x*)` decays like `exp(-gamma t / T)` while the state is where
# the condition holds. It is enforced at training states and then **verified on a dense grid
# the solver never saw**; the model is certified only on that region. This notebook:
#
# 1. fits `cdsp-sd` and reads its certificate (margin, box, sublevel);
# 2. repeats the dense check by hand;
# 3. plots the generalised squared distance beside the Euclidean one;
# 4. rolls out random starts of the certified region, and one start outside it (a warning).
#
# Units: mm, s. Every claim is an `assert` (run by `tests/test_notebooks.py`).

# %%
import warnings

import matplotlib.pyplot as plt
import numpy as np

import cdsp
from cdsp.certificates.contraction import pointwise_max_eigenvalues
from cdsp.datasets.lasa import load_lasa
from cdsp.exceptions import RegionWarning

demos = load_lasa("Sharpc")
goal = demos[0].goal

# %% [markdown]
# ## 1. Fit and certificate
#
# The region defaults to the demonstrations' bounding box (goal included) enlarged by twice
# its size per side (the certified sublevel must reach the demonstrations' starts, and the
# goal sits at the edge of their own box); `region=[[x_lo, x_hi], [y_lo, y_hi]]` gives another box. Every candidate (the
# constant-metric ones of `cdsp`, which satisfy the pointwise condition everywhere, and the
# state-dependent ones of the convex steps: A_k and M_j moved together under the linearised
# condition, a small conic problem each) goes through the dense check; the one that
# reproduces the demonstrations best is returned, so `cdsp-sd` never reproduces the training
# demonstrations worse than `cdsp`.

# %%
model = cdsp.fit(demos, method="cdsp-sd")
print(model)
region = model.certified_region
print("box", region.box, "\nsublevel V <=", region.level, "mm^2, checked on", region.n_checked, "grid states")
print("selected:", model.info["selected"], "| state-dependent:", model.info["state_dependent"])
for stage in model.info["stages"]:
    if stage["problem"] == "convex sequential":
        steps = [r for r in stage["rounds"] if "margin" in r]
        print(f"convex steps: {stage['iterations']} solves, grid margins", [round(r["margin"], 5) for r in steps])
        # a step is accepted only when the dense check passes
        assert all(r["margin"] < 0 for r in stage["rounds"] if r.get("accepted"))
assert model.certified_margin < 0
assert model.metric is None and model.metrics.shape == (model.n_components, 2, 2)
# The certified region covers every demonstration's start (sublevel of V inside the verified box).
assert np.all(model.in_certified_region(np.array([d.x[0] for d in demos])))

# %% [markdown]
# ## 2. The dense check, by hand
#
# The check states are the cell centres of a regular grid over the box, in the model's
# scaled, goal-centred coordinates `z = (x - x*) / L`. The largest eigenvalue of the
# condition over them is the certified margin. M(x) is positive definite everywhere: a convex
# combination of SPD matrices.

# %%
box = region.box.scaled(goal, model.length_scale)
grid = box.grid(region.per_axis)
eig = pointwise_max_eigenvalues(grid, model.mixture, model.a, model.metric_mixture, model.metrics, model.gamma)
print("largest eigenvalue on the grid:", eig.max(), "| Lipschitz estimate between points:", model.info["lipschitz_margin"])
assert np.isclose(eig.max(), model.certified_margin)
assert np.linalg.eigvalsh(model.metrics).min() > 0

# %% [markdown]
# ## 3. The generalised squared distance along the demonstrations
#
# Left: each demonstration's squared Euclidean distance to the goal, over its start value; it
# rises above 1 where the motion swings away. Right: `V(x)` along the same paths. Inside the
# certified region `V` must fall along the model's own trajectories (section 4); along the
# *demonstrations* it shows how well the learned metric matches their shape.

# %%
fig, (ax_e, ax_v) = plt.subplots(1, 2, figsize=(11, 3.8), sharey=False)
for demo in demos:
    e2 = np.sum((demo.x - goal) ** 2, axis=1)
    v = model.generalised_squared_distance(demo.x)
    ax_e.plot(demo.t, e2 / e2[0], color="0.4", lw=1)
    ax_v.plot(demo.t, v / v[0], color="C0", lw=1)
ax_e.set(title="|x - x*|^2 / start value", xlabel="t [s]")
ax_v.set(title="V(x) / start value", xlabel="t [s]")
fig.tight_layout()
rises = [np.max(np.sum((d.x - goal) ** 2, axis=1)) / np.sum((d.x[0] - goal) ** 2) for d in demos]
print("largest rise of the Euclidean distance above its start:", np.round(rises, 2))
assert max(rises) > 1.0  # Sharpc does swing away from the goal

# %% [markdown]
# ## 4. Rollouts: inside the certified region, and outside it
#
# 200 random starts drawn in the certified region converge, and their `V` never rises above
# the sublevel (the region is forward invariant). A start outside the region gets a
# `RegionWarning`: the model still has a field there, but no certificate.

# %%
starts = model.sample_certified_region(200, seed=0)
with warnings.catch_warnings():
    warnings.simplefilter("error", RegionWarning)  # none may leave the region
    run = model.rollout(starts, dt=demos[0].mean_dt, n_steps=5 * 999)
final = np.linalg.norm(run.x[-1] - goal, axis=1)
print("largest final distance of the 200 region starts:", final.max(), "mm")
assert np.all(final < 0.1)
v_runs = np.array([model.generalised_squared_distance(run.x[i]) for i in range(0, len(run.x), 25)])
assert np.all(v_runs <= region.level * (1 + 1e-9))

outside = region.box.upper + 20.0
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always", RegionWarning)
    model.rollout(outside, dt=demos[0].mean_dt, n_steps=10)
assert any(issubclass(w.category, RegionWarning) for w in caught)
print(caught[0].message)

# %%
fig, ax = plt.subplots(figsize=(5.5, 4.5))
for demo in demos:
    ax.plot(demo.x[:, 0], demo.x[:, 1], "k-", lw=0.8)
ax.plot(run.x[:, ::10, 0], run.x[:, ::10, 1], color="C3", lw=0.4)
lo, hi = region.box.lower, region.box.upper
ax.add_patch(plt.Rectangle(lo, *(hi - lo), fill=False, ls="--", color="C0", label="verified box"))
ax.plot(*goal, "g*", ms=12)
ax.set(title="Sharpc: demonstrations (black), region starts (red)", aspect="equal")
ax.legend()
fig.tight_layout()
