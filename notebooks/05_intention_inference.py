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
# # Where is the partner reaching? ANIE and G-MMIE on synthetic reaches
#
# The reaches here are **synthetic** (`cdsp.intent.simulator`): a 4-point arm with
# minimum-jerk, curved, person-specific motion, a head camera at 30 Hz with noise, and
# gaze maps. We train ANIE's network and G-MMIE's contracting reaching model on 10 reaches
# of one subject, then infer the goal of new reaches frame by frame.
# Every claim is an `assert`; `tests/test_notebooks.py` runs this script.

# %%
import matplotlib.pyplot as plt
import numpy as np

from cdsp.intent import simulator as sim
from cdsp.intent.anie import Anie
from cdsp.intent.baselines import nearest_goal
from cdsp.intent.camera import prefilter_steady_covariance
from cdsp.intent.gaze import prior_from_heatmap
from cdsp.intent.gmmie import Gmmie, ReachingModel
from cdsp.intent.network import train_network
from cdsp.intent.scoring import score_trial

camera = sim.default_camera()
H = camera.state_measurement_matrix()
subjects = sim.default_subjects(1)
train = sim.simulate_session(subjects[0], 10, seed=1, clutter_fraction=0.0, switch_fraction=0.0)
network = train_network(*sim.training_arrays(train, camera), weight_decay=1e-2, seed=0)
print(network.n_hidden, "hidden units; U", network.u.shape, "W", network.w.shape)
assert network.u.shape == (28, 50) and network.w.shape == (50, 24)

# %% [markdown]
# ## One reach, three estimators
# ANIE with direct evaluation of the Q function over the 4 candidates (its `point` term, see
# `cdsp.intent.anie` for why), the nearest-goal baseline, and G-MMIE with the gaze prior.

# %%
palms = [(t.z @ H)[t.onset:, 9:12] for t in train]
reaching = ReachingModel.fit(palms, [t.goal for t in train], sim.FRAME_PERIOD, n_components=4)
assert reaching.primitive.lmi_max_eig() < 0  # the contraction certificate of cdsp.fit
gmmie = Gmmie(reaching, camera.rotation, prefilter_steady_covariance(sim.FRAME_PERIOD, 0.0095)[0, 0])
anie = Anie(network, H, q_terms="point")

tests = sim.simulate_session(subjects[0], 12, seed=2, switch_fraction=0.0)
trial = tests[0]
xbar = trial.z @ H
runs = {
    "ANIE": anie.infer(trial.z, trial.goals).indices,
    "nearest goal": nearest_goal(xbar[:, 9:12], trial.goals),
    "G-MMIE (gaze)": gmmie.infer(trial.z[:, 9:12], trial.z[:, 21:24], trial.goals,
                                 prior_from_heatmap(trial.gaze_map, trial.boxes)).indices,
}
fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
axes[0].plot(trial.palm[:, 1], trial.palm[:, 0], "k-", label="palm")
axes[0].scatter(trial.goals[:, 1], trial.goals[:, 0], c=["r" if i == trial.goal_index else "gray" for i in range(4)])
axes[0].set_xlabel("y [m]"), axes[0].set_ylabel("x [m]"), axes[0].set_title("top view")
for name, idx in runs.items():
    axes[1].step(trial.t, idx, where="post", label=name)
axes[1].axhline(trial.goal_index, color="k", lw=0.5)
axes[1].set_xlabel("t [s]"), axes[1].set_ylabel("goal index"), axes[1].legend(fontsize=7)
for name, idx in runs.items():
    assert idx.shape == (trial.n_frames,) and idx[trial.arrival] in range(4)
assert runs["nearest goal"][trial.arrival] == trial.goal_index  # at arrival the hand is at the goal

# %% [markdown]
# ## Gaze helps at the start
# With a gaze prior the MAP goal is already right at motion onset in most reaches whose gaze
# is informative; with a uniform prior it is right about a quarter of the time.

# %%
right = {"uniform": 0, "gaze": 0}
informative = [t for t in tests if t.gaze_informative]
for t in informative:
    for name in right:
        prior = prior_from_heatmap(t.gaze_map, t.boxes) if name == "gaze" else None
        result = gmmie.infer(t.z[:, 9:12], t.z[:, 21:24], t.goals, prior)
        right[name] += score_trial(result.indices, t, sim.FRAME_PERIOD).correct_at[0]
print(right, "of", len(informative))
assert right["gaze"] > right["uniform"]
