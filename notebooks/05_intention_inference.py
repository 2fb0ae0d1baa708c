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

from cdsp.intent import calibration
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
train_arrays = sim.training_arrays(train, camera)
# Goal-relative inputs, folded back into the seed's form W^T sigma(U^T [x; g; 1]).
network = train_network(*train_arrays, weight_decay=3e-2, seed=0, inputs="goal_relative")
print(network.n_hidden, "hidden units; U", network.u.shape, "W", network.w.shape)
assert network.u.shape == (28, 50) and network.w.shape == (50, 24)

# %% [markdown]
# ## One reach, three estimators
# ANIE with direct evaluation of the Q function over the 4 candidates, each candidate under
# its own EKF (the E-step per candidate, see `cdsp.intent.anie`), with Q and Sigma_z calibrated
# to the data (`cdsp.intent.calibration`); the nearest-goal baseline; G-MMIE with the gaze prior.

# %%
palms = [(t.z @ H)[t.onset:, 9:12] for t in train]
reaching = ReachingModel.fit(palms, [t.goal for t in train], sim.FRAME_PERIOD, n_components=4)
assert reaching.primitive.certified_margin < 0  # the contraction certificate of cdsp.fit
gmmie = Gmmie(reaching, camera.rotation, prefilter_steady_covariance(sim.FRAME_PERIOD, 0.0095)[0, 0])
noise = float(np.sqrt(np.mean(np.array([sim.NOISE_LATERAL, sim.NOISE_LATERAL, sim.NOISE_DEPTH]) ** 2)))
sigma_z = calibration.measurement_noise(sim.FRAME_PERIOD, noise)
q_cal = calibration.process_noise(network, *train_arrays, sim.FRAME_PERIOD)
print("sqrt Q (palm pos, palm vel):", np.sqrt(q_cal[9, 9]).round(4), np.sqrt(q_cal[21, 21]).round(4),
      " sqrt Sigma_z:", np.sqrt(sigma_z[9, 9]).round(4), np.sqrt(sigma_z[21, 21]).round(4))
anie = Anie(network, H, process_noise=q_cal, measurement_noise=sigma_z, p0=sigma_z, forgetting=0.97)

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
# ## ANIE against the nearest goal on a dozen reaches
# SC1: the estimate is right, for good, before half the reach. The full benchmark
# (`cdsp bench intent`) has 120 + 134 reaches; this is a small sample of the same subject.

# %%
sc1 = {"ANIE": 0, "nearest goal": 0}
for t in tests:
    sc1["ANIE"] += score_trial(anie.infer(t.z, t.goals).indices, t, sim.FRAME_PERIOD).sc1
    sc1["nearest goal"] += score_trial(nearest_goal((t.z @ H)[:, 9:12], t.goals), t, sim.FRAME_PERIOD).sc1
print(sc1, "of", len(tests))
assert sc1["ANIE"] > sc1["nearest goal"]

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
