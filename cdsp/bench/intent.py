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

Tasks: the shared setup (simulation, training, calibration: deterministic for a seed, redone
in each worker process and kept there), one task per experiment and method (its estimator's
state, e.g. online adaptation, runs over that experiment's reaches in order) and GradEM. With
an output folder each finished task is kept in ``DIR/tasks/`` (:mod:`cdsp.bench.journal`; a
stopped run resumes with ``resume=True``), and the run writes ``DIR/results.json`` (atomically)
and ``DIR/accuracy_vs_observed.png``.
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
#: Figures the benchmark writes in its output folder.
FIGURES = ("accuracy_vs_observed.png",)
#: Methods whose SC1 is also broken down by gaze informativeness, clutter and change of mind.
BREAKDOWN_METHODS = ("gmmie_uniform", "gmmie_gaze", "anie_full", "euclidean")
#: What the identification error is.
IDENTIFICATION_ERROR = ("RMS one-step velocity error [m/s] of the model in use before each reach, on its true states "
                        "and goal (out of sample for the adapted models)")  # fmt: skip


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


def tasks() -> list[tuple[str, str]]:
    """The benchmark's tasks, in results order: ``(experiment, method)``, with the setup first and GradEM last."""
    return ([("setup", "setup")] + [(name, m) for name in ("exp1", "exp2") for m in _methods(name)]
            + [("gradem", "gradem")])  # fmt: skip


def task_id(experiment: str, method: str) -> str:
    """The name of a task in the run's journal, e.g. ``"exp2.anie_full_online"``."""
    return f"{experiment}.{method}"


@dataclasses.dataclass(frozen=True)
class Setup:
    """What every task shares: the simulated reaches, the trained network and reaching model, the noise calibration."""

    counts: dict[str, Any]
    h: np.ndarray
    ts: float
    subjects: list
    network: Any
    gmmie: Gmmie
    q_cal: np.ndarray
    sigma_z: np.ndarray
    experiments: dict[str, list]

    def noise(self) -> dict[str, np.ndarray]:
        return {"process_noise": self.q_cal, "measurement_noise": self.sigma_z, "p0": self.sigma_z}


@functools.lru_cache(maxsize=1)
def setup(quick: bool, seed: int) -> Setup:
    """Simulate, train and calibrate (deterministic for a seed; computed once per process)."""
    counts = QUICK_COUNTS if quick else FULL_COUNTS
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
    experiments = {
        "exp1": sim.simulate_session(subjects[0], counts["exp1"], seed=seed + 2),
        "exp2": [tr for i, (subject, n) in enumerate(zip(subjects[1:], counts["exp2"]))
                 for tr in sim.simulate_session(subject, n, seed=seed + 10 + i)],
    }  # fmt: skip
    return Setup(counts=counts, h=h, ts=ts, subjects=subjects, network=network, gmmie=gmmie,
                 q_cal=calibration.process_noise(network, *train_arrays, ts),
                 sigma_z=calibration.measurement_noise(ts, noise), experiments=experiments)  # fmt: skip


def run_task(experiment: str, method: str, quick: bool, seed: int) -> dict[str, Any]:
    """One task's record: the setup's description, one method over one experiment's reaches, or GradEM."""
    shared = setup(quick, seed)
    record: dict[str, Any] = {"experiment": experiment, "method": method}
    if experiment == "setup":
        record.update(
            hidden_units=shared.network.n_hidden, subjects=[s.name for s in shared.subjects],
            anie_noise={"q_sqrt_diag": np.sqrt(np.diag(shared.q_cal)).tolist(),
                        "sigma_z_sqrt_diag": np.sqrt(np.diag(shared.sigma_z)).tolist(),
                        "forgetting": FORGETTING, "inputs": NETWORK_INPUTS},
        )  # fmt: skip
        return record
    if experiment == "gradem":
        record["summary"] = _gradem(shared, seed)
        return record
    h, ts, network, noise_kw = shared.h, shared.ts, shared.network, shared.noise()
    trials = shared.experiments[experiment]
    estimator = None
    if method.startswith("anie"):
        estimator = {
            "anie_full": lambda: Anie(network, h, forgetting=FORGETTING, **noise_kw),
            "anie_point": lambda: Anie(network, h, q_terms="point", forgetting=FORGETTING, **noise_kw),
            "anie_full_shared": lambda: Anie(network, h, e_step="shared", forgetting=FORGETTING, **noise_kw),
            "anie_full_online": lambda: Anie(network, h, forgetting=FORGETTING,
                                             adaptation=SubjectAdaptation(network, ts), **noise_kw),
            "anie_full_rise": lambda: Anie(network, h, forgetting=FORGETTING, online=RiseGains(), **noise_kw),
        }[method]()  # fmt: skip
    ident: dict[str, list[float]] = {"offline": [], method: []} if method == "anie_full_online" else {method: []}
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
            if method in ("anie_full_online", "anie_full_rise"):
                truth = trial.state[trial.onset : trial.arrival + 1]
                ident[method].append(one_step_error(estimator.network, truth, trial.goal, ts))
                if method == "anie_full_online":
                    ident["offline"].append(one_step_error(network, truth, trial.goal, ts))
            result = estimator.infer(trial.z, trial.goals)
            indices = result.indices
            seconds.extend(result.frame_seconds[1:].tolist())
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
            subset = [sc for sc, keep in zip(scores, mask) if keep]
            summary[f"sc1_{label}"] = f"{sum(sc.sc1 for sc in subset)}/{len(subset)}"
    record["summary"] = summary
    if method == "gmmie_gaze":
        record["switch_detection"] = detected
    if method in ("anie_full_online", "anie_full_rise"):
        record["identification_error"] = ident
    return record


def _gradem(shared: Setup, seed: int) -> dict[str, Any]:
    """GradEM (Newton over R^3) on the first reaches of experiment 1, point Q, random candidate start."""
    rng = np.random.default_rng(seed)
    gradem = Anie(shared.network, shared.h, q_terms="point", m_step="gradem", **shared.noise())
    g_scores, g_seconds, g_errors = [], [], []
    for trial in shared.experiments["exp1"][: shared.counts["gradem"]]:
        result = gradem.infer(trial.z, trial.goals, initial_goal=trial.goals[int(rng.integers(len(trial.goals)))])
        g_scores.append(score_trial(result.indices, trial, shared.ts))
        g_seconds.extend(result.frame_seconds[1:].tolist())
        g_errors.append(float(np.linalg.norm(result.goals[trial.arrival] - trial.goal)))
    return {**_summary(g_scores, g_seconds), "median_goal_error_at_arrival_m": float(np.median(g_errors))}


def run_intent_benchmark(out_dir=None, *, quick: bool = False, seed: int = 0, figures: bool = True,
                         progress: bool = True, jobs: int = 2, resume: bool = False) -> dict[str, Any]:
    """Run the benchmark; returns the results document (and writes it with ``out_dir``).

    Args:
        out_dir: output folder (created); None writes nothing.
        quick: a few reaches only.
        seed: seed of the simulation, the network and the estimators; a run is deterministic for it.
        figures: draw ``accuracy_vs_observed.png`` (with ``out_dir``, once every task is finished).
        progress: progress bar and one line per finished task on stderr.
        jobs: worker processes (1: in this process).
        resume: reuse the finished tasks of a stopped run of the same configuration in
            ``out_dir`` (:class:`~cdsp.bench.journal.Journal`).

    Raises:
        ParameterError: ``resume`` and ``out_dir`` holds a run of another configuration.
        BenchmarkInterrupted: SIGINT / SIGTERM; ``results.json`` then holds what finished.
    """
    from cdsp.bench.journal import Journal, run_identity, run_journaled
    from cdsp.bench.runner import stop_on_signals

    counts = QUICK_COUNTS if quick else FULL_COUNTS
    pairs = tasks()
    journal = Journal(out_dir, run_identity("intent", {"quick": bool(quick), "seed": int(seed)}),
                      [task_id(*pair) for pair in pairs], resume=resume, outputs=FIGURES, progress=progress)  # fmt: skip

    def build(records: list[dict[str, Any]]) -> dict[str, Any]:
        by_task = {(r["experiment"], r["method"]): r for r in records}
        described = by_task.get(("setup", "setup"), {})
        results: dict[str, Any] = {}
        for name in ("exp1", "exp2"):
            results[name] = {m: by_task[(name, m)]["summary"] for m in _methods(name) if (name, m) in by_task}
        if ("gradem", "gradem") in by_task:
            results["gradem_exp1_subset"] = by_task[("gradem", "gradem")]["summary"]
        ident: dict[str, list[float]] = {}
        for method in ("anie_full_online", "anie_full_rise"):
            ident.update(by_task.get(("exp2", method), {}).get("identification_error", {}))
        return {
            "benchmark": "intent",
            "synthetic": True,
            "config": {
                "quick": quick, "seed": seed, "counts": {k: list(v) if isinstance(v, tuple) else v for k, v in counts.items()},
                "frame_period_s": sim.FRAME_PERIOD, "n_goals": 4, "hidden_units": described.get("hidden_units"),
                "weight_decay": WEIGHT_DECAY, "network_inputs": NETWORK_INPUTS, "forgetting": FORGETTING,
                "percent_observed": PERCENT_OBSERVED.tolist(), "subjects": described.get("subjects"),
                "jobs": jobs, "python": platform.python_version(), "started": journal.started,
            },
            "results": results,
            "switch_detection_gmmie_gaze": {name: by_task[(name, "gmmie_gaze")]["switch_detection"]
                                            for name in ("exp1", "exp2") if (name, "gmmie_gaze") in by_task},
            "identification_error_exp2": {
                "what": IDENTIFICATION_ERROR,
                **{k: float(np.mean(ident[k])) if ident.get(k) else None
                   for k in ("offline", "anie_full_online", "anie_full_rise")},
            },
            "anie_noise": described.get("anie_noise"),
        }  # fmt: skip

    def stored(name: str, result: Any) -> tuple[dict[str, Any], None]:
        if isinstance(result, BaseException):  # a bug: the document cannot be built without the task
            raise result
        return result, None

    with stop_on_signals():
        try:
            document = run_journaled(
                journal, run_task, [(e, m, bool(quick), int(seed)) for e, m in pairs], build, store=stored,
                jobs=jobs, progress=progress, desc="intent",
                describe=lambda r: f"{r['experiment']} {r['method']}" + (
                    f": SC1 {r['summary']['sc1']}/{r['summary']['n']}, SC2 {r['summary']['sc2']}/{r['summary']['n']}"
                    if "summary" in r else ""),
            )  # fmt: skip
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

    Every method has its own colour (the qualitative ``tab10`` colormap), line style and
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
    methods = list(dict.fromkeys(m for name in names for m in document["results"][name]))
    colours = colormaps["tab10"].colors
    styles = {m: (colours[i % len(colours)], _LINESTYLES[i % len(_LINESTYLES)], _MARKERS[i % len(_MARKERS)])
              for i, m in enumerate(methods)}  # fmt: skip
    axes = fig.subplots(1, len(names), squeeze=False, sharey=True)[0]
    every = max(1, len(percent) // 10)
    for ax, name in zip(axes, names):
        for method, entry in document["results"][name].items():
            colour, style, marker = styles[method]
            ax.plot(percent, 100 * np.asarray(entry["accuracy_vs_observed"]), color=colour, linestyle=style,
                    marker=marker, markersize=4, markevery=(methods.index(method) % every, every), linewidth=1.4)  # fmt: skip
        subjects = "subject S1" if name == "exp1" else "new subjects S2-S5"
        ax.set_title(f"Experiment {name[-1]} ({subjects}), synthetic reaches")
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


def format_table(document: dict[str, Any]) -> str:
    """Text table: SC1 / SC2 (reaches meeting each criterion) / mean time of inference [s] / median per-frame compute [ms] per method."""
    lines = [(f"{'experiment':<18} {'method':<20} {'n [reaches]':>11} {'SC1 [reaches]':>13} {'SC2 [reaches]':>13} "
              f"{'t_inf [s]':>9} {'frame [ms]':>10}")]  # fmt: skip
    lines.append("-" * len(lines[0]))
    for name in ("exp1", "exp2", "gradem_exp1_subset"):
        block = document["results"][name]
        entries = {"gradem": block} if name.startswith("gradem") else block
        for method, e in entries.items():
            ms = "-" if e.get("median_frame_ms") is None else f"{e['median_frame_ms']:.3f}"
            lines.append(f"{name:<18} {method:<20} {e['n']:>11} {e['sc1']:>13} {e['sc2']:>13} "
                         f"{e['mean_inference_time_s']:>9.3f} {ms:>10}")
    return "\n".join(lines)


def run_from_args(args: argparse.Namespace) -> int:
    """Handler of ``cdsp bench intent``: 0 on success, 2 on a cdsp error (one line on stderr)."""
    if args.jobs < 1:
        raise UsageError("--jobs must be positive")
    try:  # the tasks run on one BLAS thread each (tiny matrices: more threads only spin)
        document = run_intent_benchmark(args.out, quick=args.quick, seed=args.seed, figures=not args.no_figures,
                                        progress=not args.quiet, jobs=args.jobs, resume=args.resume)  # fmt: skip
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
