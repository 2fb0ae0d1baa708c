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
# # Orientation and pose primitives
#
# A gripper's task is a motion of its whole pose: where it is and how it is turned. This
# tutorial learns a **pose primitive** (a position primitive and an orientation primitive
# run side by side on one clock) from recorded poses, and checks what it promises:
#
# 1. load pose demonstrations (the real *pouring* recordings when they are on this machine,
#    otherwise synthetic ones);
# 2. fit the pose primitive and read the two certificates;
# 3. reproduce every demonstration and compare the quaternion components;
# 4. check that every reproduced quaternion is unit and that every reproduction reaches its goal,
#    also from 100 random orientations;
# 5. push the gripper and move its goal pose during playback;
# 6. save the model and load it back.
#
# Quaternions are stored scalar first, `q = (w, x, y, z)`, everywhere in cdsp. The notebook is
# generated from `notebooks/03_orientation_and_pose.py` (jupytext) and executed by
# `tests/test_notebooks.py`: every claim below is an `assert`.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from scipy.linalg import expm

import cdsp
from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat

print("cdsp", cdsp.__version__)

# %% [markdown]
# ## 1. Pose demonstrations
#
# A `cdsp.PoseDemonstration` holds times `t` (n,) [s], positions (n, 3) and unit quaternions
# (n, 4). It refuses non-unit or NaN quaternions and makes the sequence sign-continuous
# (`q` and `-q` are the same rotation, and recorders return either).
#
# The *pouring* recordings (9 kinesthetic demonstrations of 1000 samples, positions in cm)
# live in the project's shared data folder, `../shared/data/robottasks` from the project
# root. No timestamps are stored, so we put each on a uniform 10 s clock. If the folder is
# absent, we make four synthetic demonstrations instead: position and orientation error
# both decay along a stable spiral, from different starts to one goal pose.

# %%
DATA = Path(cdsp.__file__).resolve().parents[1].parent / "shared" / "data" / "robottasks" / "pouring.npy"


def synthetic_demonstrations(n_demos=4, n_samples=300, seed=0):
    """Spirals e(t) = expm(A t) e0 and x(t) = x* + expm(A t) x0, with q = q* exp(e / 2); 3 s each."""
    rng = np.random.default_rng(seed)
    goal_position, goal_q = np.array([40.0, -40.0, 25.0]), quat.from_rotation_vector([2.0, -1.0, 0.5])
    a = np.array([[-2.0, 1.5, 0.0], [-1.5, -2.0, 0.0], [0.0, 0.0, -2.5]])
    t = np.linspace(0.0, 3.0, n_samples)
    flows = np.array([expm(a * ti) for ti in t])
    demos = []
    for i in range(n_demos):
        e0, x0 = rng.normal(size=(2, 3))
        e = flows @ (1.8 * e0 / np.linalg.norm(e0))  # start 1.8 rad from the goal orientation
        x = flows @ (50.0 * x0 / np.linalg.norm(x0))  # and 50 cm from the goal position
        e[-1], x[-1] = 0.0, 0.0
        demos.append(cdsp.PoseDemonstration(t, x + goal_position, quat.multiply(goal_q, quat.from_rotation_vector(e)),
                                            label=f"synthetic[{i}]"))
    return demos


if DATA.is_file():
    recorded = np.load(DATA)  # (9, 1000, 7): px, py, pz [cm], qw, qx, qy, qz
    clock = np.linspace(0.0, 10.0, recorded.shape[1])
    demos = [cdsp.PoseDemonstration(clock, d[:, :3], d[:, 3:], label=f"pouring[{i}]") for i, d in enumerate(recorded)]
    source = "pouring recordings"
else:
    demos = synthetic_demonstrations()
    source = "synthetic spirals (the pouring recordings are not on this machine)"
print(source)
for demo in demos[:3]:
    print(demo)
final_q = np.stack([d.goal_quaternion for d in demos])
spread = max(quat.distance(a, b) for a in final_q for b in final_q)
print(f"final orientations up to {spread:.3f} rad apart")

# %% [markdown]
# ## 2. Fitting
#
# The orientation primitive works in the tangent space at the goal `q*`: its state is the
# rotation vector `e = 2 log(conj(q*) q)` [rad], it learns `edot = f(e)` with the same
# contraction machinery as positions (equilibrium `e = 0`), and it reproduces
# `q = q* exp(e / 2)`, which is unit by construction. Contraction of `f` makes `e -> 0`,
# hence `q -> q*`, from every start.
#
# The pouring recordings end at one position but at slightly different orientations.
# `fit_pose` refuses that unless `align_goals=True`: then each demonstration's orientation is
# learned relative to its own final orientation, and the model's goal is the mean one.
# `n_components=3` keeps the fit to a second or two here (the default tries K = 6, 8, 10).

# %%
try:
    fit_pose(demos, n_components=3)
    refused = False
except cdsp.DemonstrationError as exc:
    refused = True
    print("refused:", exc)
assert refused == (spread > 1e-6)

model = fit_pose(demos, n_components=3, align_goals=True)
print(model)
print(f"fit {model.info['fit_s']:.2f} s; position lmi_max_eig {model.position.certified_margin:.3g}, "
      f"orientation lmi_max_eig {model.orientation.certified_margin:.3g}")
assert model.certified and model.certified_margin < 0

# %% [markdown]
# ## 3. Reproductions
#
# Each demonstration is reproduced from its start with the model moved to that
# demonstration's own final pose (`with_goal`: the learned fields are kept, only the goal
# moves). `until_converged=True` runs until the position is within `tol` (0.1 of the data's
# units) and the orientation within `angle_tol` = 1e-3 rad of the goal.
#
# The orientation error is the log-quaternion distance `2 |log(q1 conj(q2))|`, the shortest
# arc between two orientations, averaged over time-aligned samples. One field is learned for
# all demonstrations, so it cannot follow each one more closely than they differ from one
# another: on the pouring recordings the error is of that order (with K = 3; more components
# follow them a little more closely).

# %%
POSITION_TOL, ANGLE_TOL = 0.1, 1e-3
runs = []
for demo in demos:
    own = model.with_goal(demo.goal_position, demo.goal_quaternion)
    runs.append(own.rollout(demo.start_position, demo.start_quaternion, demo.mean_dt,
                            until_converged=True, tol=POSITION_TOL, angle_tol=ANGLE_TOL))
errors = []
for demo, run in zip(demos, runs):
    n = min(len(run.t), demo.n_samples)
    errors.append(np.mean(quat.distance(run.quaternion[:n], demo.quaternion[:n])))
    print(f"{demo.label}: {len(run.t)} steps, final {run.final_distance:.3f} / {run.final_angle:.1e} rad, "
          f"mean orientation error {errors[-1]:.3f} rad")
# How far the demonstrations are from one another, sample by sample.
pairwise = np.mean([np.mean(quat.distance(a.quaternion, b.quaternion))
                    for a in demos for b in demos if a is not b and a.n_samples == b.n_samples])
print(f"mean orientation error {np.mean(errors):.3f} rad; the demonstrations differ from one another "
      f"by {pairwise:.3f} rad on average")
assert np.mean(errors) < 2.0 * pairwise

# %% [markdown]
# The orientation part follows the demonstrations' **time law** (`model.orientation.time_law`,
# see `cdsp.timing.time_law`): a positive speed factor on the learned field that makes its Lyapunov
# function decrease as it did along the demonstrations. It changes only the speed along the
# field's paths, so the certificate holds at a lower rate while the law runs and unchanged
# afterwards. Without it (`without_time_law()`) the field moves at its own speed, which a
# first-order field cannot keep at zero where demonstrations start at rest: compare the
# time-aligned errors of the two.

# %%
untimed = model.orientation.without_time_law()
untimed_errors = []
for demo in demos:
    run = untimed.with_goal(demo.goal_quaternion).rollout(demo.start_quaternion, demo.mean_dt, demo.n_samples - 1)
    untimed_errors.append(np.mean(quat.distance(run.q, demo.quaternion)))
print(f"{model.orientation.time_law}\nmean orientation error with the time law {np.mean(errors):.3f} rad, "
      f"at the field's own speed {np.mean(untimed_errors):.3f} rad")
if DATA.is_file():  # recorded demonstrations start and end at rest
    assert np.mean(errors) < 0.8 * np.mean(untimed_errors)
else:  # the synthetic spirals are the field's own paths at full speed: the law has nothing to add
    assert np.mean(errors) < 0.05  # (it averages their progress, so it costs a little there)

# %% [markdown]
# From a start no demonstration began at, the field's own path can stay far from the
# demonstrated one for most of the motion. While the law runs, the orientation part is
# therefore also **coupled** to its nominal reproduction: the timed field's reproductions from
# the demonstrations' starts, blended by (inverse squared) distance to each, pulled towards
# with a gain that ramps up from zero and stops at a push, a goal change or the law's end; the
# certified field does the rest. The pull never takes the Lyapunov function above 4x its value
# at the start (a start at the goal stays there). From a demonstration's start there is no pull. Compare a start turned 0.3 rad away from the first
# demonstration's, with and without the coupling:

# %%
demo = demos[0]
part = model.orientation.with_goal(demo.goal_quaternion)
turned = quat.multiply(quat.from_rotation_vector([0.0, 0.3, 0.0]), demo.start_quaternion)
coupled = part.rollout(turned, demo.mean_dt, demo.n_samples - 1)
uncoupled = part.with_time_law(part.time_law.without_coupling()).rollout(turned, demo.mean_dt, demo.n_samples - 1)
coupled_error = np.mean(quat.distance(coupled.q, demo.quaternion))
uncoupled_error = np.mean(quat.distance(uncoupled.q, demo.quaternion))
print(f"from 0.3 rad off {demo.label}'s start: {coupled_error:.3f} rad coupled, {uncoupled_error:.3f} rad uncoupled")
assert coupled_error < uncoupled_error

# %%
fig, axes = plt.subplots(1, 4, figsize=(15, 3.6), sharex=True)
for i, (demo, run) in enumerate(zip(demos, runs)):
    colour = plt.cm.viridis(i / max(len(demos) - 1, 1))
    # Put both on the demonstration's sign (q and -q are one rotation) before plotting components.
    shown = run.quaternion * np.sign(np.sum(run.quaternion[:1] * demo.quaternion[:1]))
    for k, ax in enumerate(axes):
        ax.plot(demo.t, demo.quaternion[:, k], color="0.6", lw=2)
        ax.plot(run.t, shown[:, k], color=colour, lw=1)
for ax, name in zip(axes, "wxyz"):
    ax.set(title=f"q_{name}", xlabel="t [s]", xlim=(0, 1.5 * demos[0].duration))
fig.suptitle(f"{source}: demonstrations (grey) and reproductions (colour)")
fig.tight_layout()

# %% [markdown]
# ## 4. The guarantees
#
# Every reproduced quaternion is unit to machine precision, and every reproduction ended
# within the tolerances. The orientation part also converges from anywhere on the sphere:
# 100 starts, 80 uniformly random and 20 at or within 1e-2 rad of the half-turn from the goal,
# rolled out together.

# %%
assert all(np.max(np.abs(np.linalg.norm(run.quaternion, axis=1) - 1.0)) < 1e-12 for run in runs)
assert all(run.converged and run.final_distance <= POSITION_TOL and run.final_angle <= ANGLE_TOL for run in runs)

rng = np.random.default_rng(1)
uniform = rng.normal(size=(80, 4))
uniform /= np.linalg.norm(uniform, axis=1, keepdims=True)
axes_ = rng.normal(size=(20, 3))
axes_ /= np.linalg.norm(axes_, axis=1, keepdims=True)
angles = np.pi - np.concatenate([[0.0], np.geomspace(1e-9, 1e-2, 19)])
half_turns = quat.multiply(model.goal_quaternion, quat.from_rotation_vector(axes_ * angles[:, None]))
starts = np.concatenate([uniform, half_turns])
spin = model.orientation.rollout(starts, demos[0].mean_dt, until_converged=True, tol=ANGLE_TOL)
final_angles = quat.distance(spin.q[-1], model.goal_quaternion[None, :])
print(f"100 starts: {len(spin.t)} steps, largest final angle {final_angles.max():.1e} rad")
assert spin.converged and np.all(final_angles <= ANGLE_TOL)
assert np.max(np.abs(np.linalg.norm(spin.q, axis=-1) - 1.0)) < 1e-12

# %% [markdown]
# ## 5. A push and a goal change during playback
#
# Events are given per step: `pushes={step: (displacement, world rotation vector)}` and
# `goal_changes={step: (position, quaternion)}`; either part may be `None`. Neither needs
# re-planning: the push just moves the state, the goal change just moves the equilibrium
# of the same learned fields. Below, a push of 10 cm and 0.8 rad at a fifth of the motion,
# then a new goal pose (15 cm away, turned 0.6 rad) at half of it.

# %%
demo = demos[0]
n = demo.n_samples
new_position = demo.goal_position + np.array([10.0, -10.0, 5.0])
new_quaternion = quat.multiply(quat.from_rotation_vector([0.0, 0.6, 0.0]), demo.goal_quaternion)
live = model.with_goal(demo.goal_position, demo.goal_quaternion).rollout(
    demo.start_position, demo.start_quaternion, demo.mean_dt, until_converged=True,
    tol=POSITION_TOL, angle_tol=ANGLE_TOL,
    pushes={n // 5: (np.array([10.0, 0.0, 0.0]), np.array([0.0, 0.0, 0.8]))},
    goal_changes={n // 2: (new_position, new_quaternion)},
)
print(f"{len(live.t)} steps, final {live.final_distance:.3f} from the new position, "
      f"{live.final_angle:.1e} rad from the new orientation")
assert live.converged and live.final_distance <= POSITION_TOL and live.final_angle <= ANGLE_TOL
np.testing.assert_allclose(live.goal_position[-1], new_position)
assert quat.distance(live.goal_quaternion[-1], new_quaternion) < 1e-12
assert np.max(np.abs(np.linalg.norm(live.quaternion, axis=1) - 1.0)) < 1e-12

# %%
fig, (ax_q, ax_d) = plt.subplots(1, 2, figsize=(12, 3.8))
shown = quat.make_continuous(live.quaternion)  # q and -q are one rotation: plot without sign jumps
for k, name in enumerate("wxyz"):
    ax_q.plot(live.t, shown[:, k], label=f"q_{name}")
for step, what, height in ((n // 5, "push", 1.2), (n // 2, "goal change", 1.05)):
    for ax in (ax_q, ax_d):
        ax.axvline(live.t[step], color="k", ls=":", lw=1)
    ax_q.text(live.t[step], height, f" {what}", ha="left", va="center")
ax_q.set(xlabel="t [s]", ylim=(-1.1, 1.3), title="reproduced quaternion")
ax_q.legend(loc="lower right", ncol=4)
ax_d.semilogy(live.t, np.linalg.norm(live.position - live.goal_position, axis=1), label="position error")
ax_d.semilogy(live.t, quat.distance(live.quaternion, live.goal_quaternion), label="angle to goal [rad]")
ax_d.set(xlabel="t [s]", title="distance to the goal in force")
ax_d.legend()
fig.tight_layout()

# %% [markdown]
# ## 6. Saving and loading
#
# `cdsp.save` writes the pose primitive as one JSON file (kind `"pose"`, both parts nested);
# `cdsp.load` re-checks both certificates before handing the model back. The twist (linear
# and angular velocity) of the loaded model is the same to the last bit.

# %%
with tempfile.TemporaryDirectory() as folder:
    path = cdsp.save(model, Path(folder) / "pose.json")
    loaded = cdsp.load(path)
for position, q in zip(demo.position[::100], demo.quaternion[::100]):
    for mine, theirs in zip(loaded.twist(position, q), model.twist(position, q)):
        assert np.array_equal(mine, theirs)
print(loaded)
