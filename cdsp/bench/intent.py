"""``cdsp bench intent``: intention inference on synthetic reaches (seed chapter 2, experiments 1-2).

Protocol (all data from :mod:`cdsp.intent.simulator`, synthetic), repeated for each simulator
seed (``seeds``, 5 by default: seed ``s`` draws its own subjects, scenes, reaches and noise,
and trains its own models; see :func:`streams`):

- Train on subject S1: 10 reaches (spread-out scenes, no change of mind). The ANIE networks
  (goal-relative and absolute inputs, :func:`cdsp.intent.network.train_network`) are trained
  on them, and so is G-MMIE's contracting reaching model (:meth:`cdsp.intent.gmmie.ReachingModel.fit`).
- Experiment 1 (Table 2.6.1): 120 new reaches of S1 (new starts and goals, clutter, changes
  of mind). Experiment 2 (Table 2.6.2): 134 reaches of new subjects S2-S5 (24, 18, 12, 80);
  online learning is kept across a subject's reaches and reset between subjects.
- ANIE configurations (:data:`VARIANTS`): the seed's as written (``anie_seed``: one EKF
  under g_hat, P0 = 0.2 I, Q = 0.1 I, Sigma_z = 0.2 I, absolute inputs ``[x; g]``, the plain
  sum of Q terms) and ours (``anie_full``: one EKF per candidate, calibrated noise,
  goal-relative inputs, forgetting 0.97), with an ablation that changes one thing at a time
  from the seed's (``anie_seed_*``) and from ours (``anie_full_*``), experiment 1.
- Online learning (experiment 2): the seed's RISE identifier (sub-stepped, in normalised units:
  the network's inputs and its outputs each at unit spread over the training data,
  :mod:`cdsp.intent.rise`) on ours at 1, 0.3 and 0.1 times the seed's adaptation gains, once
  per frame (the discretisation the seed's laws were first judged on), and on the seed's
  ANIE; in physical units and with only the W law (to show what the units and the hidden layer's
  laws do); the reach-by-reach least-squares refit of the output layer (``anie_full_rls``,
  :mod:`cdsp.intent.adaptation`), our alternative.
- Other methods: nearest goal (Euclidean), the unsupervised GMM library, ANIE with the point
  term of Q (``anie_point``), GradEM (Newton over R^3) on the first 20 reaches of experiment
  1, G-MMIE with a uniform and with the gaze prior.
- Online learning is judged by: SC1 against the offline model; the identifier's state error
  ``x~`` (RMS over the state's components, normalised units) against the share of each reach
  observed and over a subject's reaches, the quantity whose convergence the seed proves; the
  one-step model error before each reach (the model about to be used, on the reach's true
  states and goal, so out of sample); the relative change of the weights.
- Scores (:mod:`cdsp.intent.scoring`) per seed: SC1, SC2, mean time of inference, correctness
  vs percentage of the reach observed (figure, as the seed's Fig. 2.6.9), median per-frame
  compute time; then mean and standard deviation over the seeds (sample sd, ``ddof = 1``; 0
  with one seed), laid out as the seed's Tables 2.6.1 and 2.6.2.

Tasks, per seed: the shared setup (simulation, training, calibration: deterministic for a
seed, redone in each worker process and kept there), one task per experiment and method (its
estimator's state, e.g. online adaptation, runs over that experiment's reaches in order) and
GradEM. With an output folder each finished task is kept in ``DIR/tasks/``
(:mod:`cdsp.bench.journal`; a stopped run resumes with ``resume=True``), and the run writes
``DIR/results.json`` (atomically) and ``DIR/accuracy_vs_observed.png``. Results are
deterministic for given seeds: two runs give the same document except for the wall-clock
fields of :data:`cdsp.bench.journal.TIMING_KEYS`.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import CdspError, UsageError
from cdsp.intent import calibration
from cdsp.intent import simulator as sim
from cdsp.intent.adaptation import SubjectAdaptation, one_step_error
from cdsp.intent.anie import Anie
from cdsp.intent.baselines import GmmLibraryEstimator, nearest_goal
from cdsp.intent.camera import prefilter_steady_covariance
from cdsp.intent.gaze import prior_from_heatmap
from cdsp.intent.gmmie import Gmmie, ReachingModel
from cdsp.intent.network import train_network
from cdsp.intent.rise import DEFAULT_SUBSTEPS, Normalisation, RiseGains
from cdsp.intent.scoring import PERCENT_OBSERVED, score_trial

#: Reaches per subject: full run (the seed's sizes) and quick run.
FULL_COUNTS = {"train": 10, "exp1": 120, "exp2": (24, 18, 12, 80), "gradem": 20}
QUICK_COUNTS = {"train": 4, "exp1": 2, "exp2": (1, 1, 1, 1), "gradem": 1}
#: Simulator seeds of a run, by default.
DEFAULT_SEEDS = 5
#: Weight decay of the offline networks.
WEIGHT_DECAY = 3e-2
#: Discount of old frames in our ANIE's accumulated Q (chosen on validation reaches, other seeds).
FORGETTING = 0.97
#: The seed's noise levels (its section 2.6): P0, Q, Sigma_z, times I.
SEED_NOISE = {"p0": 0.2, "process_noise": 0.1, "measurement_noise": 0.2}
#: Factors of the seed's RISE adaptation gains in the gain sweep.
GAIN_SWEEP = (1.0, 0.3, 0.1)
#: Figures the benchmark writes in its output folder.
FIGURES = ("accuracy_vs_observed.png",)
#: Methods whose SC1 is also broken down by gaze informativeness, clutter and change of mind.
BREAKDOWN_METHODS = ("gmmie_uniform", "gmmie_gaze", "anie_full", "anie_seed", "euclidean")
#: Methods drawn in the figure (the others are in results.json).
FIGURE_METHODS = ("euclidean", "gmm", "anie_seed", "anie_full", "anie_seed_rise", "anie_full_rise",
                  "anie_full_rls", "gmmie_uniform", "gmmie_gaze")  # fmt: skip
#: What the identification errors are.
ONE_STEP_ERROR = ("RMS one-step velocity error [m/s] of the model in use before each reach, on its true states "
                  "and goal (out of sample for the adapted models)")  # fmt: skip
IDENTIFIER_ERROR = ("RMS over the 24 state components of the RISE identifier's error x~ = x_EKF - xhat_id, in "
                    "normalised units (each component divided by its spread in the training states; in m and m/s for the "
                    "physical-units variant)")  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Variant:
    """An ANIE configuration of the benchmark.

    Attributes:
        label: what it is, or what it changes from the configuration it is compared with.
        inputs: network inputs, ``"absolute"`` (the seed's ``[x; g]``) or ``"goal_relative"``.
        noise: ``"seed"`` (:data:`SEED_NOISE`) or ``"calibrated"`` (:mod:`cdsp.intent.calibration`).
        e_step: ``"shared"`` (the seed's) or ``"per_goal"``.
        forgetting: discount of old Q terms (1: the seed's plain sum).
        q_terms: ``"full"`` or ``"point"``.
        online: None, ``"rise"`` or ``"rls"``.
        gain: factor of the seed's RISE adaptation gains.
        substeps: RISE sub-steps per frame.
        units: RISE's units, ``"normalised"`` (:meth:`~cdsp.intent.rise.Normalisation.for_network`:
            the training states and goals, and the network's outputs, each at unit spread) or ``"physical"``.
        laws: which RISE weight laws run: ``"all"`` or ``"w"`` (the output layer's only).
    """

    label: str
    inputs: str = "goal_relative"
    noise: str = "calibrated"
    e_step: str = "per_goal"
    forgetting: float = FORGETTING
    q_terms: str = "full"
    online: str | None = None
    gain: float = 1.0
    substeps: int = DEFAULT_SUBSTEPS
    units: str = "normalised"
    laws: str = "all"


_SEED = {"inputs": "absolute", "noise": "seed", "e_step": "shared", "forgetting": 1.0}
_RISE = {"online": "rise"}
#: Every ANIE configuration, by method name.
VARIANTS: dict[str, Variant] = {
    "anie_seed": Variant("the seed's ANIE as written: shared EKF, seed noise, absolute inputs, no forgetting", **_SEED),
    "anie_seed_bank": Variant("seed + E-step bank (one EKF per candidate)", **{**_SEED, "e_step": "per_goal"}),
    "anie_seed_calibrated": Variant("seed + calibrated noise (Q, Sigma_z from data)", **{**_SEED, "noise": "calibrated"}),
    "anie_seed_relative": Variant("seed + goal-relative network inputs", **{**_SEED, "inputs": "goal_relative"}),
    "anie_seed_forgetting": Variant(f"seed + forgetting {FORGETTING}", **{**_SEED, "forgetting": FORGETTING}),
    "anie_full": Variant("ours: E-step bank, calibrated noise, goal-relative inputs, forgetting"),
    "anie_full_shared": Variant("ours - E-step bank (the seed's shared EKF)", e_step="shared"),
    "anie_full_seednoise": Variant("ours - calibrated noise (the seed's 0.2 I, 0.1 I, 0.2 I)", noise="seed"),
    "anie_full_absolute": Variant("ours - goal-relative inputs (the seed's absolute [x; g])", inputs="absolute"),
    "anie_full_noforgetting": Variant("ours - forgetting (the seed's plain sum)", forgetting=1.0),
    "anie_point": Variant("ours with the point term of Q only", q_terms="point"),
    "anie_seed_rise": Variant("the seed's ANIE as written with its RISE update (gains x1, sub-stepped, normalised)",
                              **_SEED, **_RISE),
    "anie_full_rise": Variant("ours + RISE, the seed's gains (x1), sub-stepped, normalised units", **_RISE),
    "anie_full_rise_x03": Variant("ours + RISE, 0.3 x the seed's adaptation gains", gain=0.3, **_RISE),
    "anie_full_rise_x01": Variant("ours + RISE, 0.1 x the seed's adaptation gains", gain=0.1, **_RISE),
    "anie_full_rise_frame": Variant("ours + RISE, seed gains, one Euler step per frame (no sub-steps)", substeps=1,
                                    **_RISE),
    "anie_full_rise_physical": Variant("ours + RISE, seed gains, sub-stepped, in physical units (m, m/s)",
                                       units="physical", **_RISE),
    "anie_full_rise_w": Variant("ours + RISE, seed gains, only the W law (U_x and U_g kept)", laws="w", **_RISE),
    "anie_full_rls": Variant("ours + reach-by-reach least-squares refit of W (our alternative to RISE)", online="rls"),
}
#: The gain sweep's methods, by gain factor.
GAIN_METHODS = {1.0: "anie_full_rise", 0.3: "anie_full_rise_x03", 0.1: "anie_full_rise_x01"}
#: Ablation rows (experiment 1), in table order: from the seed's, then from ours.
ABLATION = ("anie_seed", "anie_seed_bank", "anie_seed_calibrated", "anie_seed_relative", "anie_seed_forgetting",
            "anie_full", "anie_full_shared", "anie_full_seednoise", "anie_full_absolute", "anie_full_noforgetting")
#: Labels of the other methods.
LABELS = {
    "euclidean": "nearest goal (Euclidean distance)", "gmm": "unsupervised GMM library",
    "gmmie_uniform": "G-MMIE, uniform prior", "gmmie_gaze": "G-MMIE, gaze prior",
    "gradem": "GradEM (Newton over R^3, point Q), first reaches of exp. 1",
    **{name: v.label for name, v in VARIANTS.items()},
}  # fmt: skip
#: Columns of the seed's tables, in order (the seed's three first, then the rest).
TABLE_COLUMNS = {
    "exp1": ("euclidean", "gmm", "anie_seed", "anie_full"),
    "exp2": ("euclidean", "gmm", "anie_seed_rise", "anie_seed", "anie_full", "anie_full_rise", "anie_full_rls"),
}
_BASELINES = ("euclidean", "gmm")
_GMMIE = ("gmmie_uniform", "gmmie_gaze")


def _methods(experiment: str) -> list[str]:
    """Methods of an experiment, in results order."""
    if experiment == "exp1":
        anie = [*ABLATION, "anie_point"]
    else:
        anie = ["anie_seed", "anie_seed_rise", "anie_full", "anie_point", "anie_full_shared", "anie_full_rls",
                *GAIN_METHODS.values(), "anie_full_rise_frame", "anie_full_rise_physical", "anie_full_rise_w"]  # fmt: skip
    return [*_BASELINES, *anie, *_GMMIE]


def streams(seed: int) -> dict[str, Any]:
    """The random streams of replicate ``seed``: distinct between replicates (seed 0: the earlier single-seed run's)."""
    base = 100 * int(seed)
    return {"subjects": base, "train": base + 1, "exp1": base + 2, "exp2": [base + 10 + i for i in range(4)],
            "models": int(seed)}  # fmt: skip


def _summary(scores: list, seconds: list[float]) -> dict[str, Any]:
    return {
        "n": len(scores),
        "sc1": int(sum(s.sc1 for s in scores)),
        "sc2": int(sum(s.sc2 for s in scores)),
        "mean_inference_time_s": float(np.mean([s.inference_time for s in scores])) if scores else None,
        "accuracy_vs_observed": np.mean([s.correct_at for s in scores], axis=0).tolist() if scores else None,
        "median_frame_ms": 1e3 * statistics.median(seconds) if seconds else None,
    }


def tasks(seeds: list[int]) -> list[tuple[str, str, int]]:
    """The benchmark's tasks, in results order: ``(experiment, method, seed)``; per seed the setup first and GradEM last."""
    return [t for s in seeds for t in ([("setup", "setup", s)] + [(name, m, s) for name in ("exp1", "exp2")
            for m in _methods(name)] + [("gradem", "gradem", s)])]  # fmt: skip


def task_id(experiment: str, method: str, seed: int) -> str:
    """The name of a task in the run's journal, e.g. ``"s0.exp2.anie_full_rls"``."""
    return f"s{seed}.{experiment}.{method}"


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every task of one seed shares: the reaches, the trained models, the noise calibration."""

    counts: dict[str, Any]
    h: np.ndarray
    ts: float
    subjects: list
    networks: dict[str, Any]
    q_cal: dict[str, np.ndarray]
    sigma_z: np.ndarray
    normalisations: dict[str, Normalisation]
    gmmie: Gmmie
    experiments: dict[str, list]

    def noise(self, kind: str, inputs: str) -> dict[str, Any]:
        if kind == "seed":
            return dict(SEED_NOISE)
        return {"process_noise": self.q_cal[inputs], "measurement_noise": self.sigma_z, "p0": self.sigma_z}

    def estimator(self, variant: Variant) -> Anie:
        network = self.networks[variant.inputs]
        kw: dict[str, Any] = dict(self.noise(variant.noise, variant.inputs), e_step=variant.e_step,
                                  forgetting=variant.forgetting, q_terms=variant.q_terms)  # fmt: skip
        if variant.online == "rise":
            gains = RiseGains().scaled(variant.gain)
            if variant.laws == "w":
                gains = dataclasses.replace(gains, gamma_ux=0.0, gamma_ug=0.0)
            kw.update(online=gains, online_substeps=variant.substeps,
                      online_normalisation=self.normalisations[variant.inputs] if variant.units == "normalised" else None)
        elif variant.online == "rls":
            kw["adaptation"] = SubjectAdaptation(network, self.ts)
        return Anie(network, self.h, ts=self.ts, **kw)


@functools.lru_cache(maxsize=2)
def setup(quick: bool, seed: int) -> Setup:
    """Simulate, train and calibrate for one seed (deterministic; computed once per process and seed)."""
    counts = QUICK_COUNTS if quick else FULL_COUNTS
    rs = streams(seed)
    camera = sim.default_camera()
    h = camera.state_measurement_matrix()
    ts = sim.FRAME_PERIOD
    subjects = sim.default_subjects(4, seed=rs["subjects"])
    train = sim.simulate_session(subjects[0], counts["train"], seed=rs["train"], clutter_fraction=0.0,
                                 switch_fraction=0.0)  # fmt: skip
    train_arrays = sim.training_arrays(train, camera)
    networks = {inputs: train_network(*train_arrays, weight_decay=WEIGHT_DECAY, seed=rs["models"], inputs=inputs)
                for inputs in ("goal_relative", "absolute")}  # fmt: skip
    palm_paths = [(tr.z @ h)[tr.onset:, 9:12] for tr in train]
    reaching = ReachingModel.fit(palm_paths, [tr.goal for tr in train], ts, seed=rs["models"])
    noise = float(np.sqrt(np.mean(np.array([sim.NOISE_LATERAL, sim.NOISE_LATERAL, sim.NOISE_DEPTH]) ** 2)))
    gmmie = Gmmie(reaching, camera.rotation, prefilter_steady_covariance(ts, noise)[0, 0], ts=ts)
    experiments = {
        "exp1": sim.simulate_session(subjects[0], counts["exp1"], seed=rs["exp1"]),
        "exp2": [tr for subject, n, s in zip(subjects[1:], counts["exp2"], rs["exp2"], strict=True)
                 for tr in sim.simulate_session(subject, n, seed=s)],
    }  # fmt: skip
    return Setup(counts=counts, h=h, ts=ts, subjects=subjects, networks=networks,
                 q_cal={k: calibration.process_noise(net, *train_arrays, ts) for k, net in networks.items()},
                 sigma_z=calibration.measurement_noise(ts, noise),
                 normalisations={k: Normalisation.for_network(net, train_arrays[0], train_arrays[1])
                                 for k, net in networks.items()},
                 gmmie=gmmie, experiments=experiments)  # fmt: skip


def _describe_setup(shared: Setup) -> dict[str, Any]:
    lengths = {name: [tr.n_frames for tr in trials] for name, trials in shared.experiments.items()}
    reach = {name: [tr.arrival - tr.onset for tr in trials] for name, trials in shared.experiments.items()}
    net = shared.networks["goal_relative"]
    norm = shared.normalisations["goal_relative"]
    return {
        "hidden_units": net.n_hidden, "subjects": [s.name for s in shared.subjects],
        "frames_per_reach": {k: [int(min(v)), int(np.median(v)), int(max(v))] for k, v in lengths.items()},
        "frames_onset_to_arrival": {k: [int(min(v)), int(np.median(v)), int(max(v))] for k, v in reach.items()},
        "anie_noise": {"q_sqrt_diag": np.sqrt(np.diag(shared.q_cal["goal_relative"])).tolist(),
                       "sigma_z_sqrt_diag": np.sqrt(np.diag(shared.sigma_z)).tolist(),
                       "forgetting": FORGETTING, "seed_noise": SEED_NOISE},
        "weights_norm_physical": {"u_x": float(np.linalg.norm(net.u_x)), "w": float(np.linalg.norm(net.w))},
        "weights_norm_normalised": {"u_x": float(np.linalg.norm(norm.state[:, None] * net.u_x)),
                                    "w": float(np.linalg.norm(net.w / norm.output[None, :])),
                                    "w_outputs_in_state_units": float(np.linalg.norm(net.w / norm.state[None, :]))},
        "normalisation": {"state": norm.state.tolist(), "goal": norm.goal.tolist(), "output": norm.output.tolist(),
                          "rate_1_per_s": norm.rate.tolist()},
    }  # fmt: skip


def _percent_samples(values: np.ndarray, onset: int, arrival: int) -> np.ndarray:
    at = np.round(onset + PERCENT_OBSERVED / 100.0 * (arrival - onset)).astype(int)
    return values[at]


def run_task(experiment: str, method: str, quick: bool, seed: int) -> dict[str, Any]:
    """One task's record: the setup's description, one method over one experiment's reaches, or GradEM."""
    shared = setup(quick, seed)
    record: dict[str, Any] = {"experiment": experiment, "method": method, "seed": seed}
    if experiment == "setup":
        record.update(_describe_setup(shared))
        return record
    if experiment == "gradem":
        record["summary"] = _gradem(shared, seed)
        return record
    h, ts = shared.h, shared.ts
    trials = shared.experiments[experiment]
    variant = VARIANTS.get(method)
    estimator = shared.estimator(variant) if variant is not None else None
    online = variant is not None and variant.online is not None
    track = online or method in ("anie_full", "anie_seed")
    per_reach: dict[str, list] = {"subject": [], "one_step_error": []}
    if variant is not None and variant.online == "rise":
        per_reach.update(identifier_error=[], weight_change=[])
    id_curves = []
    library = GmmLibraryEstimator(seed=seed) if method == "gmm" else None
    scores, seconds = [], []
    detected = {"switch_trials": 0, "detected": 0, "false_alarms": 0}
    current = None
    for trial in trials:
        if trial.subject != current:
            current = trial.subject
            if estimator is not None:
                estimator.reset_adaptation()  # adaptation is kept across a subject's reaches only
        palm = (trial.z @ h)[:, 9:12]
        if method == "euclidean":
            indices = nearest_goal(palm, trial.goals)
        elif method == "gmm":
            started = time.perf_counter()
            indices = library.infer(palm, trial.goals)
            seconds.append((time.perf_counter() - started) / trial.n_frames)
            library.learn(palm[trial.onset:])
        elif estimator is not None:
            if track and experiment == "exp2":
                truth = trial.state[trial.onset : trial.arrival + 1]
                per_reach["subject"].append(trial.subject)
                per_reach["one_step_error"].append(one_step_error(estimator.network, truth, trial.goal, ts))
            result = estimator.infer(trial.z, trial.goals)
            indices = result.indices
            seconds.extend(result.frame_seconds[1:].tolist())
            if result.identifier_error is not None:
                err = result.identifier_error
                id_curves.append(_percent_samples(err, trial.onset, trial.arrival))
                per_reach["identifier_error"].append(float(np.mean(err[trial.onset : trial.arrival + 1])))
                per_reach["weight_change"].append(estimator.identifier.weight_change())
        else:
            prior = prior_from_heatmap(trial.gaze_map, trial.boxes) if method == "gmmie_gaze" else None
            result = shared.gmmie.infer(trial.z[:, 9:12], trial.z[:, 21:24], trial.goals, prior)
            indices = result.indices
            seconds.extend(result.frame_seconds[1:].tolist())
            switched = trial.switch_frame is not None
            detected["switch_trials"] += switched
            detected["detected"] += switched and len(result.switches) > 0
            detected["false_alarms"] += (not switched) and len(result.switches) > 0
        scores.append(score_trial(indices, trial, ts))
    summary = _summary(scores, seconds)
    if method in BREAKDOWN_METHODS:  # what explains the numbers
        for label, mask in (("informative_gaze", [t.gaze_informative for t in trials]),
                            ("cluttered", [t.cluttered for t in trials]),
                            ("change_of_mind", [t.switch_frame is not None for t in trials])):  # fmt: skip
            subset = [sc for sc, keep in zip(scores, mask, strict=True) if keep]
            summary[f"sc1_{label}"] = f"{sum(sc.sc1 for sc in subset)}/{len(subset)}"
    record["summary"] = summary
    if method == "gmmie_gaze":
        record["switch_detection"] = detected
    if per_reach["subject"]:
        record["per_reach"] = per_reach
    if id_curves:
        record["identifier_error_vs_observed"] = np.mean(id_curves, axis=0).tolist()
    return record


def _gradem(shared: Setup, seed: int) -> dict[str, Any]:
    """GradEM (Newton over R^3) on the first reaches of experiment 1, point Q, random candidate start."""
    rng = np.random.default_rng(seed)
    network = shared.networks["goal_relative"]
    gradem = Anie(network, shared.h, q_terms="point", m_step="gradem", **shared.noise("calibrated", "goal_relative"))
    g_scores, g_seconds, g_errors = [], [], []
    for trial in shared.experiments["exp1"][: shared.counts["gradem"]]:
        result = gradem.infer(trial.z, trial.goals, initial_goal=trial.goals[int(rng.integers(len(trial.goals)))])
        g_scores.append(score_trial(result.indices, trial, shared.ts))
        g_seconds.extend(result.frame_seconds[1:].tolist())
        g_errors.append(float(np.linalg.norm(result.goals[trial.arrival] - trial.goal)))
    return {**_summary(g_scores, g_seconds), "median_goal_error_at_arrival_m": float(np.median(g_errors))}


# --------------------------------------------------------------------------- aggregation over seeds
def mean_sd(values: list[float]) -> dict[str, Any]:
    """Mean and sample standard deviation (0 for one value) of per-seed values, with the values."""
    values = [float(v) for v in values]
    return {"mean": float(np.mean(values)), "sd": float(np.std(values, ddof=1)) if len(values) > 1 else 0.0,
            "per_seed": values}  # fmt: skip


def _aggregate(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-seed summaries of one method -> mean and sd over the seeds."""
    frame_ms = [e["median_frame_ms"] for e in entries if e.get("median_frame_ms") is not None]
    out = {
        "n": entries[0]["n"], "seeds": len(entries),
        "sc1": mean_sd([e["sc1"] for e in entries]), "sc2": mean_sd([e["sc2"] for e in entries]),
        "mean_inference_time_s": mean_sd([e["mean_inference_time_s"] for e in entries]),
        "accuracy_vs_observed": np.mean([e["accuracy_vs_observed"] for e in entries], axis=0).tolist(),
        "median_frame_ms": float(np.median(frame_ms)) if frame_ms else None,
    }  # fmt: skip
    if "median_goal_error_at_arrival_m" in entries[0]:
        out["median_goal_error_at_arrival_m"] = mean_sd([e["median_goal_error_at_arrival_m"] for e in entries])
    return out


def _by_subject_halves(values: list[float], subjects: list[str]) -> dict[str, float | None]:
    """Mean of ``values`` over the first and over the second half of each subject's reaches (None without two reaches each)."""
    first, second = [], []
    for name in dict.fromkeys(subjects):
        own = [v for v, s in zip(values, subjects, strict=True) if s == name]
        if len(own) < 2:
            return {"first_half": None, "second_half": None}
        first += own[: len(own) // 2]
        second += own[len(own) // 2 :]
    return {"first_half": float(np.mean(first)), "second_half": float(np.mean(second))}


def _halves(reach: list[dict[str, Any]], key: str) -> dict[str, float | None]:
    """Mean over the seeds of :func:`_by_subject_halves` of ``key``."""
    halves = [_by_subject_halves(p[key], p["subject"]) for p in reach]
    return {k: None if any(h[k] is None for h in halves) else float(np.mean([h[k] for h in halves]))
            for k in ("first_half", "second_half")}  # fmt: skip


def _online_learning(by_task: dict, seeds: list[int]) -> dict[str, Any]:
    """Experiment 2's online learning: SC1 against offline, identifier and one-step errors, weight change."""
    rows = []
    for name in ("anie_full", "anie_full_rls", *GAIN_METHODS.values(), "anie_full_rise_frame",
                 "anie_full_rise_physical", "anie_full_rise_w", "anie_seed", "anie_seed_rise"):  # fmt: skip
        records = [by_task.get(("exp2", name, s)) for s in seeds]
        if any(r is None for r in records):
            continue
        variant = VARIANTS[name]
        row: dict[str, Any] = {"method": name, "label": variant.label,
                               "gain": variant.gain if variant.online == "rise" else None,
                               "substeps": variant.substeps if variant.online == "rise" else None,
                               "units": variant.units if variant.online == "rise" else None,
                               "sc1": mean_sd([r["summary"]["sc1"] for r in records])}  # fmt: skip
        base = "anie_seed" if name.startswith("anie_seed") else "anie_full"
        offline = [by_task.get(("exp2", base, s)) for s in seeds]
        if name != base and all(r is not None for r in offline):
            row["sc1_minus_offline"] = mean_sd([r["summary"]["sc1"] - o["summary"]["sc1"]
                                                for r, o in zip(records, offline, strict=True)])  # fmt: skip
        reach = [r.get("per_reach") for r in records]
        if all(p is not None for p in reach):
            row["one_step_error_m_s"] = mean_sd([np.mean(p["one_step_error"]) for p in reach])
            row["one_step_error_by_subject_half"] = _halves(reach, "one_step_error")
            if "identifier_error" in reach[0]:
                row["identifier_error"] = mean_sd([np.mean(p["identifier_error"]) for p in reach])
                row["identifier_error_by_subject_half"] = _halves(reach, "identifier_error")
                row["identifier_error_vs_observed"] = np.mean([r["identifier_error_vs_observed"] for r in records],
                                                              axis=0).tolist()  # fmt: skip
                row["weight_change_end_of_subject"] = mean_sd([
                    np.mean([w for w, s, nxt in zip(p["weight_change"], p["subject"], p["subject"][1:] + [None], strict=True)
                             if s != nxt]) for p in reach])  # fmt: skip
        rows.append(row)
    return {"what": {"one_step_error_m_s": ONE_STEP_ERROR, "identifier_error": IDENTIFIER_ERROR,
                     "weight_change_end_of_subject": "|theta - theta_0| / |theta_0| of (W_v, U_x, U_g) in normalised "
                     "units (inputs and outputs at unit spread) after a subject's last reach, mean over subjects",
                     "by_subject_half": "mean over the first and over the second half of each subject's reaches"},
            "rows": rows}  # fmt: skip


def _seed_table(results: dict[str, Any], experiment: str, counts: dict[str, Any]) -> dict[str, Any]:
    """The layout of the seed's Table 2.6.1 / 2.6.2: one column per method, mean and sd over seeds per row."""
    block = results.get(experiment, {})
    columns = [m for m in TABLE_COLUMNS[experiment] if m in block] + [
        m for m in block if m not in TABLE_COLUMNS[experiment]]
    rows: list[dict[str, Any]] = []
    if experiment == "exp1":
        rows.append({"row": "No. of training sets", "values": [0 if m in _BASELINES else counts["train"]
                                                               for m in columns]})  # fmt: skip
    rows.append({"row": "No. of test sets", "values": [block[m]["n"] for m in columns]})
    for key, row in (("sc1", "No. of successful tests (SC1)"), ("sc2", "No. of successful tests (SC2)"),
                     ("mean_inference_time_s", "Average time of inference (sec.)")):  # fmt: skip
        rows.append({"row": row, "mean": [block[m][key]["mean"] for m in columns],
                     "sd": [block[m][key]["sd"] for m in columns]})  # fmt: skip
    title = {"exp1": "Table 2.6.1: Test statistics of experiment 1 (subject S1, synthetic reaches)",
             "exp2": "Table 2.6.2: Test statistics of experiment 2 (new subjects S2-S5, synthetic reaches)"}[experiment]
    return {"title": title, "columns": columns, "labels": [LABELS[m] for m in columns], "rows": rows}


def _ablation(results: dict[str, Any]) -> list[dict[str, Any]]:
    block = results.get("exp1", {})
    return [{"method": m, "changes": LABELS[m], **{k: block[m][k] for k in ("sc1", "sc2", "mean_inference_time_s")}}
            for m in ABLATION if m in block]  # fmt: skip


def run_intent_benchmark(out_dir=None, *, quick: bool = False, seed: int = 0, seeds: int = DEFAULT_SEEDS,
                         figures: bool = True, progress: bool = True, jobs: int = 2,
                         resume: bool = False, executor: Any = None) -> dict[str, Any]:  # fmt: skip
    """Run the benchmark; returns the results document (and writes it with ``out_dir``).

    Args:
        out_dir: output folder (created); None writes nothing.
        quick: a few reaches only.
        seed: the first simulator seed; the run uses ``seed, seed + 1, ..., seed + seeds - 1``.
        seeds: number of simulator seeds (replicates).
        figures: draw ``accuracy_vs_observed.png`` (with ``out_dir``, once every task is finished).
        progress: progress bar and one line per finished task on stderr.
        jobs: worker processes (1: in this process).
        resume: reuse the finished tasks of a stopped run of the same configuration in
            ``out_dir`` (:class:`~cdsp.bench.journal.Journal`).
        executor: where the tasks run (:mod:`cdsp.executor`; default the pool).

    Raises:
        ParameterError: a negative seed or fewer than one seed; ``resume`` and ``out_dir``
            holds a run of another configuration.
        BenchmarkInterrupted: SIGINT / SIGTERM; ``results.json`` then holds what finished.
    """
    from cdsp.bench.journal import Journal, run_identity, run_journaled
    from cdsp.bench.runner import stop_on_signals
    from cdsp.exceptions import ParameterError

    if int(seed) != seed or seed < 0:
        raise ParameterError(f"seed must be a non-negative integer, got {seed}")
    if int(seeds) != seeds or seeds < 1:
        raise ParameterError(f"seeds must be a positive integer, got {seeds}")
    seed_list = [int(seed) + i for i in range(int(seeds))]
    counts = QUICK_COUNTS if quick else FULL_COUNTS
    triples = tasks(seed_list)
    journal = Journal(out_dir, run_identity("intent", {"quick": bool(quick), "seeds": seed_list}),
                      [task_id(*t) for t in triples], resume=resume, outputs=FIGURES, progress=progress)  # fmt: skip

    def build(records: list[dict[str, Any]]) -> dict[str, Any]:
        by_task = {(r["experiment"], r["method"], r["seed"]): r for r in records}
        per_seed: dict[str, Any] = {}
        for s in seed_list:
            entry: dict[str, Any] = {}
            for name in ("exp1", "exp2"):
                entry[name] = {m: by_task[(name, m, s)]["summary"] for m in _methods(name) if (name, m, s) in by_task}
            if ("gradem", "gradem", s) in by_task:
                entry["gradem_exp1_subset"] = by_task[("gradem", "gradem", s)]["summary"]
            described = by_task.get(("setup", "setup", s))
            if described is not None:
                entry["setup"] = {k: v for k, v in described.items() if k not in ("experiment", "method", "seed")}
            entry["switch_detection_gmmie_gaze"] = {
                name: by_task[(name, "gmmie_gaze", s)]["switch_detection"]
                for name in ("exp1", "exp2") if (name, "gmmie_gaze", s) in by_task}  # fmt: skip
            per_seed[str(s)] = entry
        results: dict[str, Any] = {}
        for name in ("exp1", "exp2", "gradem_exp1_subset"):
            block: dict[str, Any] = {}
            for m in (["gradem"] if name.startswith("gradem") else _methods(name)):
                entries = [per_seed[str(s)].get(name, {}) for s in seed_list]
                entries = [e if name.startswith("gradem") else e.get(m) for e in entries]
                if entries and all(e for e in entries):  # every seed finished
                    block[m] = _aggregate(entries)
            results[name] = block
        first = per_seed[str(seed_list[0])].get("setup", {})
        return {
            "benchmark": "intent",
            "synthetic": True,
            "config": {
                "quick": quick, "seeds": seed_list, "streams": {str(s): streams(s) for s in seed_list},
                "counts": {k: list(v) if isinstance(v, tuple) else v for k, v in counts.items()},
                "frame_period_s": sim.FRAME_PERIOD, "n_goals": 4, "hidden_units": first.get("hidden_units"),
                "weight_decay": WEIGHT_DECAY, "forgetting": FORGETTING, "seed_noise": SEED_NOISE,
                "rise_substeps": DEFAULT_SUBSTEPS, "gain_sweep": list(GAIN_SWEEP),
                "percent_observed": PERCENT_OBSERVED.tolist(), "subjects": first.get("subjects"),
                "sd": "sample standard deviation over the seeds (ddof = 1; 0 with one seed)",
                "jobs": jobs, "python": platform.python_version(), "started": journal.started,
            },
            "labels": {m: LABELS[m] for m in dict.fromkeys([*_methods("exp1"), *_methods("exp2"), "gradem"])},
            "tables": {"table_2_6_1": _seed_table(results, "exp1", counts),
                       "table_2_6_2": _seed_table(results, "exp2", counts)},
            "ablation_exp1": _ablation(results),
            "online_learning_exp2": _online_learning(by_task, seed_list),
            "results": results,
            "per_seed": per_seed,
        }  # fmt: skip

    def stored(name: str, result: Any) -> tuple[dict[str, Any], None]:
        if isinstance(result, BaseException):  # a bug: the document cannot be built without the task
            raise result
        return result, None

    def describe(r: dict[str, Any]) -> str:
        text = f"seed {r['seed']} {r['experiment']} {r['method']}"
        if "summary" in r:
            text += f": SC1 {r['summary']['sc1']}/{r['summary']['n']}, SC2 {r['summary']['sc2']}/{r['summary']['n']}"
        return text

    with stop_on_signals():
        try:
            document = run_journaled(
                journal, run_task, [(e, m, bool(quick), s) for e, m, s in triples], build, store=stored,
                jobs=jobs, progress=progress, desc="intent", describe=describe, executor=executor,
            )
        finally:
            setup.cache_clear()  # kept for the tasks of one run (jobs=1), not beyond
        if journal.out is not None and figures:
            plot_accuracy(document, journal.out / "accuracy_vs_observed.png")
    return document


#: Line styles and markers cycled with the qualitative colours of ``tab10`` in :func:`plot_accuracy`.
_LINESTYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "h", "<")


def plot_accuracy(document: dict[str, Any], path: Path) -> Path:
    """Correctness vs percentage of the reach observed, one panel per experiment (cf. seed Fig. 2.6.9).

    Only :data:`FIGURE_METHODS` are drawn (results.json has every method). Every method has its own colour (the qualitative ``tab10`` colormap), line style and
    marker, the same in both panels; one legend right of the panels names them all.
    """
    from matplotlib import colormaps
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(13, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    percent = np.asarray(document["config"]["percent_observed"], dtype=float)
    names = [name for name in ("exp1", "exp2") if name in document["results"]]
    methods = [m for m in FIGURE_METHODS if any(m in document["results"][name] for name in names)]
    colours = colormaps["tab10"].colors
    styles = {m: (colours[i % len(colours)], _LINESTYLES[i % len(_LINESTYLES)], _MARKERS[i % len(_MARKERS)])
              for i, m in enumerate(methods)}  # fmt: skip
    axes = fig.subplots(1, len(names), squeeze=False, sharey=True)[0]
    every = max(1, len(percent) // 10)
    for ax, name in zip(axes, names, strict=True):
        for method, entry in document["results"][name].items():
            if method not in styles:
                continue
            colour, style, marker = styles[method]
            ax.plot(percent, 100 * np.asarray(entry["accuracy_vs_observed"]), color=colour, linestyle=style,
                    marker=marker, markersize=4, markevery=(methods.index(method) % every, every), linewidth=1.4)  # fmt: skip
        subjects = "subject S1" if name == "exp1" else "new subjects S2-S5"
        seeds = len(document["config"].get("seeds", [0]))
        ax.set_title(f"Experiment {name[-1]} ({subjects}), synthetic, mean of {seeds} seed(s)")
        ax.set_xlabel("reach observed [%]")
        ax.set_ylabel("reaches with correct estimate [%]")
        ax.set_ylim(0, 102)
        ax.grid(alpha=0.3)
    handles = [Line2D([], [], color=c, linestyle=ls, marker=mk, markersize=4, linewidth=1.4,
                      label=m + ("" if all(m in document["results"][n] for n in names) else " (exp. 2 only)"))
               for m, (c, ls, mk) in styles.items()]  # fmt: skip
    fig.legend(handles=handles, loc="outside right center", title="method (both panels)", fontsize=8)
    fig.suptitle("Intention inference: share of reaches whose goal estimate is correct vs how much of the reach was observed")
    from cdsp.bench.figures import _save

    return _save(fig, path)


def redraw(run: Any, out: Path) -> list[Path]:
    """Draw a finished run's figure again into ``out`` from its results (:func:`cdsp.bench.figures.redraw_figures`)."""
    return [plot_accuracy(run.document, out / "accuracy_vs_observed.png")]



def _pm(entry: dict[str, Any], digits: int) -> str:
    return f"{entry['mean']:.{digits}f} +- {entry['sd']:.{digits}f}"


def format_table(document: dict[str, Any]) -> str:
    """Text tables: per experiment and method, SC1 / SC2 [reaches] and time of inference [s] as mean +- sd over
    the seeds, median compute per frame [ms]; then the ablation and the online learning of experiment 2."""
    header = (f"{'experiment':<18} {'method':<22} {'n [reaches]':>11} {'SC1 [reaches]':>15} {'SC2 [reaches]':>15} "
              f"{'t_inf [s]':>15} {'frame [ms]':>10}")  # fmt: skip
    lines = [header, "-" * len(header)]
    for name in ("exp1", "exp2", "gradem_exp1_subset"):
        for method, e in document["results"].get(name, {}).items():
            ms = "-" if e.get("median_frame_ms") is None else f"{e['median_frame_ms']:.3f}"
            lines.append(f"{name:<18} {method:<22} {e['n']:>11} {_pm(e['sc1'], 1):>15} {_pm(e['sc2'], 1):>15} "
                         f"{_pm(e['mean_inference_time_s'], 3):>15} {ms:>10}")  # fmt: skip
    ablation = document.get("ablation_exp1") or []
    if ablation:
        lines += ["", "ablation, experiment 1 (one change at a time; mean +- sd over the seeds)",
                  f"{'method':<22} {'SC1 [reaches]':>15} {'SC2 [reaches]':>15} {'t_inf [s]':>15}  changes"]
        for row in ablation:
            lines.append(f"{row['method']:<22} {_pm(row['sc1'], 1):>15} {_pm(row['sc2'], 1):>15} "
                         f"{_pm(row['mean_inference_time_s'], 3):>15}  {row['changes']}")  # fmt: skip
    online = (document.get("online_learning_exp2") or {}).get("rows") or []
    if online:
        lines += ["", "online learning, experiment 2 (mean +- sd over the seeds; errors: see results.json 'what')",
                  (f"{'method':<22} {'SC1 [reaches]':>15} {'SC1 - offline':>15} {'1-step err [m/s]':>17} "
                   f"{'identifier err':>15} {'weight change':>15}")]  # fmt: skip
        for row in online:
            cells = [_pm(row["sc1"], 1), _pm(row["sc1_minus_offline"], 1) if "sc1_minus_offline" in row else "-",
                     _pm(row["one_step_error_m_s"], 4) if "one_step_error_m_s" in row else "-",
                     _pm(row["identifier_error"], 4) if "identifier_error" in row else "-",
                     _pm(row["weight_change_end_of_subject"], 3) if "weight_change_end_of_subject" in row else "-"]
            lines.append(f"{row['method']:<22} {cells[0]:>15} {cells[1]:>15} {cells[2]:>17} {cells[3]:>15} {cells[4]:>15}")
    return "\n".join(lines)


def run_from_args(args: argparse.Namespace) -> int:
    """Handler of ``cdsp bench intent``: 0 on success, 2 on bad input or a cdsp error (one line on stderr)."""
    if args.jobs < 1:
        raise UsageError("--jobs must be positive")
    if args.seeds < 1:
        raise UsageError(f"--seeds must be a positive number of simulator seeds, got {args.seeds}")
    if args.seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, got {args.seed}")
    try:  # the tasks run on one BLAS thread each (tiny matrices: more threads only spin)
        document = run_intent_benchmark(args.out, quick=args.quick, seed=args.seed, seeds=args.seeds,
                                        figures=not args.no_figures, progress=not args.quiet, jobs=args.jobs,
                                        resume=args.resume, executor=args.executor)  # fmt: skip
    except (CdspError, OSError) as exc:
        print(f"cdsp bench intent: {exc}", file=sys.stderr)
        return 2
    seeds = document["config"]["seeds"]
    print(f"intent benchmark (synthetic reaches), seeds {seeds[0]}-{seeds[-1]}, {document['wall_s']:.1f} s")
    print(format_table(document))
    print(f"wrote {args.out / 'results.json'}")
    return 0
