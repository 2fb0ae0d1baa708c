"""``cdsp bench intent``: intention inference on synthetic reaches (seed chapter 2, experiments 1-2).

Protocol (all data from :mod:`cdsp.intent.simulator`, synthetic, fixed seeds):

- Train on subject S1: 10 reaches (spread-out scenes, no change of mind). The ANIE network
  is trained on them (:func:`cdsp.intent.network.train_network`), and so is G-MMIE's
  contracting reaching model (:meth:`cdsp.intent.gmmie.ReachingModel.fit`).
- Experiment 1 (Table 2.6.1): 120 new reaches of S1 (new starts and goals, clutter, changes
  of mind). Experiment 2 (Table 2.6.2): 134 reaches of new subjects S2-S5 (24, 18, 12, 80);
  ANIE offline and with online learning (RISE identifier; adaptation kept across a subject's
  reaches, reset between subjects), side by side.
- ANIE's setup: goal-relative network inputs (:mod:`cdsp.intent.network`), Q and Sigma_z
  calibrated (:mod:`cdsp.intent.calibration`), one EKF per candidate (``e_step="per_goal"``),
  forgetting 0.97 (chosen on validation reaches of other seeds); see the report below for
  the seed's settings side by side.
- Methods: nearest goal (Euclidean), the unsupervised GMM library; ANIE with the full Q
  expansion (``anie_full``), with its point term (``anie_point``), and with the seed's shared
  E-step under g_hat (``anie_full_shared``), direct evaluation over the 4 candidates; in
  experiment 2 also ANIE with reach-by-reach adaptation (``anie_full_online``,
  :mod:`cdsp.intent.adaptation`) and with the seed's per-frame RISE laws
  (``anie_full_rise``); GradEM (Newton over R^3) on the first 20 reaches of experiment 1;
  G-MMIE with a uniform and with the gaze prior.
- Identification error (experiment 2): before each reach, the one-step velocity error of the
  model about to be used, on the reach's true (simulator) states with its true goal, for the
  offline network and the adapted ones (so each adapted figure is out of sample).
- Scores (:mod:`cdsp.intent.scoring`): SC1, SC2, mean time of inference, correctness vs
  percentage of the reach observed (figure, as the seed's Fig. 2.6.9), median per-frame
  compute time.

Writes ``DIR/results.json`` (atomically) and ``DIR/accuracy_vs_observed.png``.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.intent import simulator as sim
from cdsp.intent import calibration
from cdsp.intent.adaptation import SubjectAdaptation, one_step_error
from cdsp.intent.anie import Anie
from cdsp.intent.baselines import GmmLibraryEstimator, nearest_goal
from cdsp.intent.camera import prefilter_steady_covariance
from cdsp.intent.gaze import prior_from_heatmap
from cdsp.intent.gmmie import Gmmie, ReachingModel
from cdsp.intent.network import train_network
from cdsp.intent.rise import RiseGains
from cdsp.intent.scoring import PERCENT_OBSERVED, score_trial

#: Reaches per subject: full run and quick run.
FULL_COUNTS = {"train": 10, "exp1": 120, "exp2": (24, 18, 12, 80), "gradem": 20}
QUICK_COUNTS = {"train": 10, "exp1": 6, "exp2": (2, 2, 1, 1), "gradem": 2}
#: Weight decay of the offline network.
WEIGHT_DECAY = 3e-2
#: Network inputs (see cdsp.intent.network).
NETWORK_INPUTS = "goal_relative"
#: Discount of old frames in ANIE's accumulated Q (chosen on validation reaches, other seeds).
FORGETTING = 0.97


def _methods(experiment: str) -> list[str]:
    base = ["euclidean", "gmm", "anie_full", "anie_point", "anie_full_shared"]
    if experiment == "exp2":
        base += ["anie_full_online", "anie_full_rise"]
    return base + ["gmmie_uniform", "gmmie_gaze"]


def _summary(scores: list, seconds: list[float]) -> dict[str, Any]:
    return {
        "n": len(scores),
        "sc1": int(sum(s.sc1 for s in scores)),
        "sc2": int(sum(s.sc2 for s in scores)),
        "mean_inference_time_s": float(np.mean([s.inference_time for s in scores])) if scores else None,
        "accuracy_vs_observed": np.mean([s.correct_at for s in scores], axis=0).tolist() if scores else None,
        "median_frame_ms": 1e3 * statistics.median(seconds) if seconds else None,
    }


def run_intent_benchmark(out_dir=None, *, quick: bool = False, seed: int = 0, figures: bool = True,
                         progress: bool = True) -> dict[str, Any]:
    """Run the benchmark; returns the results document (and writes it with ``out_dir``)."""
    from cdsp.io import strict_jsonable, write_json_atomic

    counts = QUICK_COUNTS if quick else FULL_COUNTS
    tic = time.perf_counter()
    camera = sim.default_camera()
    h = camera.state_measurement_matrix()
    ts = sim.FRAME_PERIOD
    subjects = sim.default_subjects(4, seed=seed)
    train = sim.simulate_session(subjects[0], counts["train"], seed=seed + 1, clutter_fraction=0.0, switch_fraction=0.0)
    train_arrays = sim.training_arrays(train, camera)
    network = train_network(*train_arrays, weight_decay=WEIGHT_DECAY, seed=seed, inputs=NETWORK_INPUTS)
    palm_paths = [(tr.z @ h)[tr.onset:, 9:12] for tr in train]
    reaching = ReachingModel.fit(palm_paths, [tr.goal for tr in train], ts, seed=seed)
    noise = float(np.sqrt(np.mean(np.array([sim.NOISE_LATERAL, sim.NOISE_LATERAL, sim.NOISE_DEPTH]) ** 2)))
    gmmie = Gmmie(reaching, camera.rotation, prefilter_steady_covariance(ts, noise)[0, 0], ts=ts)
    sigma_z = calibration.measurement_noise(ts, noise)
    q_cal = calibration.process_noise(network, *train_arrays, ts)
    noise_kw = {"process_noise": q_cal, "measurement_noise": sigma_z, "p0": sigma_z}
    experiments = {
        "exp1": sim.simulate_session(subjects[0], counts["exp1"], seed=seed + 2),
        "exp2": [tr for i, (subject, n) in enumerate(zip(subjects[1:], counts["exp2"]))
                 for tr in sim.simulate_session(subject, n, seed=seed + 10 + i)],
    }
    estimators = {
        "anie_full": Anie(network, h, forgetting=FORGETTING, **noise_kw),
        "anie_point": Anie(network, h, q_terms="point", forgetting=FORGETTING, **noise_kw),
        "anie_full_shared": Anie(network, h, e_step="shared", forgetting=FORGETTING, **noise_kw),
        "anie_full_online": Anie(network, h, forgetting=FORGETTING, adaptation=SubjectAdaptation(network, ts), **noise_kw),
        "anie_full_rise": Anie(network, h, forgetting=FORGETTING, online=RiseGains(), **noise_kw),
    }
    ident: dict[str, list[float]] = {"offline": [], "anie_full_online": [], "anie_full_rise": []}
    results: dict[str, Any] = {}
    switch_log: dict[str, Any] = {}
    for name, trials in experiments.items():
        methods = _methods(name)
        scores = {m: [] for m in methods}
        seconds = {m: [] for m in methods}
        library = GmmLibraryEstimator(seed=seed)
        current = None
        detected = {"switch_trials": 0, "detected": 0, "false_alarms": 0}
        for i, trial in enumerate(trials):
            if trial.subject != current:
                current = trial.subject
                for estimator in estimators.values():
                    estimator.reset_adaptation()
            xbar = trial.z @ h
            palm = xbar[:, 9:12]
            for method in methods:
                if method == "euclidean":
                    indices = nearest_goal(palm, trial.goals)
                elif method == "gmm":
                    started = time.perf_counter()
                    indices = library.infer(palm, trial.goals)
                    seconds[method].append((time.perf_counter() - started) / trial.n_frames)
                elif method.startswith("anie"):
                    if method in ident:
                        truth = trial.state[trial.onset : trial.arrival + 1]
                        ident[method].append(one_step_error(estimators[method].network, truth, trial.goal, ts))
                        if method == "anie_full_online":
                            ident["offline"].append(one_step_error(network, truth, trial.goal, ts))
                    result = estimators[method].infer(trial.z, trial.goals)
                    indices = result.indices
                    seconds[method].extend(result.frame_seconds[1:].tolist())
                else:
                    prior = prior_from_heatmap(trial.gaze_map, trial.boxes) if method == "gmmie_gaze" else None
                    result = gmmie.infer(trial.z[:, 9:12], trial.z[:, 21:24], trial.goals, prior)
                    indices = result.indices
                    seconds[method].extend(result.frame_seconds[1:].tolist())
                    if method == "gmmie_gaze":
                        switched = trial.switch_frame is not None
                        detected["switch_trials"] += switched
                        detected["detected"] += switched and len(result.switches) > 0
                        detected["false_alarms"] += (not switched) and len(result.switches) > 0
                scores[method].append(score_trial(indices, trial, ts))
            library.learn(palm[trial.onset:])
            if progress and (i + 1) % 20 == 0:
                print(f"[bench intent] {name}: {i + 1}/{len(trials)} reaches", file=sys.stderr, flush=True)
        results[name] = {m: _summary(scores[m], seconds[m]) for m in methods}
        # Breakdowns that explain the numbers: by gaze informativeness, clutter, change of mind.
        for m in ("gmmie_uniform", "gmmie_gaze", "anie_full", "euclidean"):
            for label, mask in (("informative_gaze", [t.gaze_informative for t in trials]),
                                ("cluttered", [t.cluttered for t in trials]),
                                ("change_of_mind", [t.switch_frame is not None for t in trials])):
                subset = [s for s, keep in zip(scores[m], mask) if keep]
                results[name][m][f"sc1_{label}"] = f"{sum(s.sc1 for s in subset)}/{len(subset)}"
        switch_log[name] = detected

    # GradEM (Newton over R^3) on the first reaches of experiment 1, point Q, random candidate start.
    rng = np.random.default_rng(seed)
    gradem = Anie(network, h, q_terms="point", m_step="gradem", **noise_kw)
    g_scores, g_seconds, g_errors = [], [], []
    for trial in experiments["exp1"][: counts["gradem"]]:
        result = gradem.infer(trial.z, trial.goals, initial_goal=trial.goals[int(rng.integers(len(trial.goals)))])
        g_scores.append(score_trial(result.indices, trial, ts))
        g_seconds.extend(result.frame_seconds[1:].tolist())
        g_errors.append(float(np.linalg.norm(result.goals[trial.arrival] - trial.goal)))
    results["gradem_exp1_subset"] = {**_summary(g_scores, g_seconds), "median_goal_error_at_arrival_m": float(np.median(g_errors))}

    document = strict_jsonable({
        "benchmark": "intent",
        "synthetic": True,
        "config": {
            "quick": quick, "seed": seed, "counts": {k: list(v) if isinstance(v, tuple) else v for k, v in counts.items()},
            "frame_period_s": ts, "n_goals": 4, "hidden_units": network.n_hidden, "weight_decay": WEIGHT_DECAY,
            "network_inputs": NETWORK_INPUTS, "forgetting": FORGETTING,
            "percent_observed": PERCENT_OBSERVED.tolist(),
            "subjects": [s.name for s in subjects], "python": platform.python_version(),
            "started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        },
        "results": results,
        "switch_detection_gmmie_gaze": switch_log,
        "identification_error_exp2": {
            "what": "RMS one-step velocity error [m/s] of the model in use before each reach, on its true states "
                    "and goal (out of sample for the adapted models)",
            **{k: float(np.mean(v)) if v else None for k, v in ident.items()},
        },
        "anie_noise": {"q_sqrt_diag": np.sqrt(np.diag(q_cal)).tolist(), "sigma_z_sqrt_diag": np.sqrt(np.diag(sigma_z)).tolist(),
                       "forgetting": FORGETTING, "inputs": NETWORK_INPUTS},
        "wall_s": time.perf_counter() - tic,
    })
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        if figures:
            plot_accuracy(document, out / "accuracy_vs_observed.png")
        write_json_atomic(document, out / "results.json")
    return document


def plot_accuracy(document: dict[str, Any], path: Path) -> Path:
    """Correctness vs percentage of the reach observed, one panel per experiment (cf. seed Fig. 2.6.9)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    percent = document["config"]["percent_observed"]
    for i, name in enumerate(("exp1", "exp2")):
        ax = fig.add_subplot(1, 2, i + 1)
        for method, entry in document["results"][name].items():
            ax.plot(percent, 100 * np.asarray(entry["accuracy_vs_observed"]), label=method,
                    linestyle="--" if method.startswith("gmmie") else "-")
        ax.set_title(f"{'Experiment 1 (S1)' if name == 'exp1' else 'Experiment 2 (new subjects)'} [synthetic]")
        ax.set_xlabel("percentage of reach observed")
        ax.set_ylabel("reaches with correct estimate [%]")
        ax.set_ylim(0, 102)
        ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    from cdsp.bench.figures import _save

    return _save(fig, path)


def format_table(document: dict[str, Any]) -> str:
    """Text table: SC1 / SC2 / mean time of inference / median per-frame compute per method."""
    lines = [f"{'experiment':<8} {'method':<20} {'n':>4} {'SC1':>5} {'SC2':>5} {'t_inf [s]':>9} {'frame [ms]':>10}"]
    lines.append("-" * len(lines[0]))
    for name in ("exp1", "exp2", "gradem_exp1_subset"):
        block = document["results"][name]
        entries = {"gradem": block} if name.startswith("gradem") else block
        for method, e in entries.items():
            ms = "-" if e.get("median_frame_ms") is None else f"{e['median_frame_ms']:.3f}"
            lines.append(f"{name[:8]:<8} {method:<20} {e['n']:>4} {e['sc1']:>5} {e['sc2']:>5} "
                         f"{e['mean_inference_time_s']:>9.3f} {ms:>10}")
    return "\n".join(lines)


def register(suites: Any) -> None:
    """Add ``intent`` to the ``cdsp bench`` suites (an argparse subparsers object)."""
    parser = suites.add_parser(
        "intent", help="intention inference on synthetic reaches (ANIE, G-MMIE, baselines)",
        description="Train on one synthetic subject, test on the same subject (experiment 1) and on new "
        "subjects with online learning (experiment 2); write DIR/results.json and "
        "DIR/accuracy_vs_observed.png. The reaches are synthetic (cdsp.intent.simulator).",
    )
    parser.add_argument("--out", type=Path, default=Path("bench_intent"), metavar="DIR",
                        help="output folder (default: ./bench_intent)")
    parser.add_argument("--quick", action="store_true", help="a few reaches only (smoke test)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--no-figures", action="store_true", help="write results.json only")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    parser.set_defaults(handler=run_from_args)


def run_from_args(args: argparse.Namespace) -> int:
    """Handler of ``cdsp bench intent``: 0 on success, 2 on a cdsp error (one line on stderr)."""
    from threadpoolctl import threadpool_limits

    from cdsp.exceptions import CdspError

    try:
        with threadpool_limits(limits=1):  # tiny matrices: more BLAS threads only spin
            document = run_intent_benchmark(args.out, quick=args.quick, seed=args.seed,
                                            figures=not args.no_figures, progress=not args.quiet)
    except (CdspError, OSError) as exc:
        print(f"cdsp bench intent: {exc}", file=sys.stderr)
        return 2
    print(f"intent benchmark (synthetic reaches), {document['wall_s']:.1f} s")
    print(format_table(document))
    ident = document.get("identification_error_exp2", {})
    if ident.get("offline") is not None:
        print("identification error exp2 [m/s]: " + ", ".join(f"{k} {v:.4f}" for k, v in ident.items() if k != "what"))
    print(f"wrote {args.out / 'results.json'}")
    return 0
