"""Cross-validation of ``cdsp-warp``'s (and ``cdsp-sd``'s) hyper-parameters on training demonstrations only.

For every LASA motion, the training demonstrations of the holdout protocol (the first 4 of 7;
the 3 test demonstrations are never read) are split leave-one-out: each configuration is fitted
on 3 and scored by the SEA of its reproduction of the 4th from its start (a reproduction that
does not end within 0.1 mm of the goal after 5x its duration scores inf). The configuration
with the least mean over motions of the mean leave-one-out SEA becomes the default of
:class:`cdsp.learn.options.WarpOptions` (or of the method's fit options; docs/certified_accuracy.md has the
tables).

``--demonstrations all`` splits all 7 demonstrations of each motion instead and also scores each
configuration's fit on all 7 (protocol all). That reads the test demonstrations of both
protocols, so it never chooses a default: it asks whether a fit that chose its settings per
motion from its own folds would do better (``--summarize`` prints what each motion's folds choose).

    python benchmarks/warp_selection.py --out benchmarks/results/warp_selection
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import cdsp
from cdsp.bench.evaluation import evaluate_primitive
from cdsp.bench.lasa import HOLDOUT_TRAIN
from cdsp.datasets.lasa import load_lasa, resolve_shapes
from cdsp.exceptions import CdspError
from cdsp.io import write_json_atomic

#: name -> (method, warp options[, other fit options]); "cdsp" is the plain constant-metric fit.
#: The first round had no bound on the warp's compression (min_singular_value 0); the second varies it.
#: Rounds 1-4 ran before the pursuit search existed: their configurations keep the worst-points search.
#: Rounds 1-6 ran before the probe's refit at a faster rate (refit_rate), rounds 1-10 before the probe
#: judged every candidate (select_by_probe): their configurations keep neither.
#: Rounds 1-11 (and the twelfth's other arm) ran with the trajectory problem capped at 30 iterations.
#: Rounds 1-17 refitted only a model that fails the probe itself (refit_passed_over off).
_ONLY_FAILED = {"refit_passed_over": False}
_BEFORE_PROBE = {"refit_rate": 1.0, "select_by_probe": False, "trajectory_iterations": 30, **_ONLY_FAILED}
_WORST = {"search": "worst-points", "radii": 16, **_BEFORE_PROBE}
_PURSUIT = {"search": "pursuit", "pursuit_min_radius": 0.05, "radii": 16, "pursuit_centres": 256, **_BEFORE_PROBE}
CONFIGS: dict[str, tuple] = {
    "cdsp": ("cdsp", None),
    **{f"reproduction@{n}": ("cdsp-warp", {**_WORST, "target": "reproduction", "steps": n, "min_singular_value": 0.0})
       for n in (25, 50, 100, 200)},
    "reproduction@50 no plain": ("cdsp-warp", {**_WORST, "target": "reproduction", "steps": 50, "keep_plain": False,
                                               "min_singular_value": 0.0}),
    "lines@100": ("cdsp-warp", {**_WORST, "target": "lines", "steps": 100, "min_singular_value": 0.0}),
    **{f"reproduction@100 sigma>={f:g}": ("cdsp-warp", {**_WORST, "target": "reproduction", "steps": 100, "min_singular_value": f})
       for f in (0.1, 0.3)},
    # third round: the weight of the trajectory problem (0: cdsp-warp without it), each latent fit
    # scored in x (run into benchmarks/results/trajectory_selection/)
    **{f"trajectory {w:g}": ("cdsp-warp", {**_WORST, "trajectory_weight": float(w)}) for w in (0, 1, 10, 100)},
    # fourth round, from weight 10: more shooting nodes, more warp steps, both
    "trajectory 10 + 50 nodes": ("cdsp-warp", {**_WORST, "trajectory_nodes": 50}),
    "trajectory 10 + 200 steps": ("cdsp-warp", {**_WORST, "steps": 200}),
    "trajectory 10 + 50 nodes + 200 steps": ("cdsp-warp", {**_WORST, "trajectory_nodes": 50, "steps": 200}),
    # fifth round, from the defaults (weight 10, 50 nodes): how matching steps are proposed (run into
    # benchmarks/results/matching_selection/)
    "worst-points": ("cdsp-warp", _WORST),
    **{f"{search} from {r:g}": ("cdsp-warp", {**_PURSUIT, "search": search, "pursuit_min_radius": r})
       for search in ("pursuit", "both") for r in (0.05, 0.15)},
    # sixth round, from the fifth's starting point (run beside it into benchmarks/results/gamma_selection/):
    # the contraction rate gamma of every field cdsp-warp fits (1: the seed's)
    **{f"gamma {g:g}": ("cdsp-warp", _WORST, {"gamma": float(g)}) for g in (2, 3)},
    "pursuit from 0.05 on 128 centres x 8 radii": ("cdsp-warp", {**_PURSUIT, "pursuit_centres": 128, "radii": 8}),
    "pursuit from 0.05 + gamma 2": ("cdsp-warp", _PURSUIT, {"gamma": 2.0}),
    # seventh round, from the fifth's choice (pursuit, 256 x 16; the convergence rule of the selection
    # since): a model that fails the probe (cdsp.learn.warp.fit.probe_distance) refitted at twice gamma
    # (run into benchmarks/results/refit_selection/, beside the fifth's choice re-run)
    "pursuit without refit": ("cdsp-warp", _PURSUIT),
    "pursuit with refit at 2 gamma": ("cdsp-warp", {**_PURSUIT, "refit_rate": 2.0}),
    # eighth round, from the seventh's choice (no refit): the candidates whose conditioning the pursuit checks
    "pursuit tries 200": ("cdsp-warp", {**_PURSUIT, "pursuit_tries": 200}),
    # ninth round, the fifth's trends continued: a smaller least radius, more centres
    "pursuit from 0.025": ("cdsp-warp", {**_PURSUIT, "pursuit_min_radius": 0.025}),
    "pursuit on 512 centres": ("cdsp-warp", {**_PURSUIT, "pursuit_centres": 512}),
    # tenth round: a candidate that fails the conditioning check shortened further (down to 1/64 against 1/4)
    "pursuit halvings 6": ("cdsp-warp", {**_PURSUIT, "pursuit_halvings": 6}),
    # eleventh round, after the fit was made faster (the seventh's two re-run beside it, into
    # benchmarks/results/refit_default/): every candidate judged by the probe, the refit when none passes
    "pursuit with probe selection and refit at 2 gamma": ("cdsp-warp", {**_PURSUIT, "refit_rate": 2.0,
                                                                       "select_by_probe": True}),
    # twelfth round (benchmarks/results/twelfth_round/), from the eleventh's choice, whose folds it does
    # not re-run (the same code gives them bitwise): matching every 5th point (against every 10th), and
    # 50 trajectory iterations (against 30; the default since)
    "default matching every 5th point": ("cdsp-warp", {"sample_every": 5, "trajectory_iterations": 30, **_ONLY_FAILED}),
    "default with 50 trajectory iterations": ("cdsp-warp", {"trajectory_iterations": 50, **_ONLY_FAILED}),
    # thirteenth round (benchmarks/results/thirteenth_round/), from the twelfth's choice (50 iterations,
    # whose folds it does not re-run): 80 iterations, and the trajectory problem's weight 30 (against 10)
    "default with 80 trajectory iterations": ("cdsp-warp", {"trajectory_iterations": 80, "trajectory_weight": 10.0, **_ONLY_FAILED}),
    "default with trajectory weight 30": ("cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 30.0, **_ONLY_FAILED}),
    # fourteenth round (benchmarks/results/fourteenth_round/), from the twelfth's choice (whose folds it does
    # not re-run): the contraction rate gamma of every field (the sixth round tried 2 and 3 only)
    **{f"default with gamma {g:g}": ("cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0, **_ONLY_FAILED},
                                     {"gamma": float(g)}) for g in (0.5, 0.25)},
    # fifteenth round (benchmarks/results/fifteenth_round/): the trajectory refit's branch alone at 0.5 and
    # 0.25 of gamma, by a warp option trajectory_rate that lost (154.1 and 167.0) and was removed; its
    # configurations ran at commit c5be867
    # sixteenth round (benchmarks/results/sixteenth_round/), from the twelfth's choice: the warp's bound on
    # compression with the pursuit (the second round chose 0.1 over 0.3 with worst-points matching)
    **{f"default with min_singular_value {f:g}": ("cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0,
                                                                "min_singular_value": float(f), **_ONLY_FAILED})
       for f in (0.05, 0.2)},
    # seventeenth round (benchmarks/results/seventeenth_round/): the base field's reproductions matched onto
    # from the starts spread 1.5x and 2x about their mean, by a warp option start_spread that the folds could
    # not tell from 1 (143.3 and 176.9 against 145.4) and was removed; its configurations ran at commit f644997
    # eighteenth round (benchmarks/results/eighteenth_round/), from the twelfth's choice: the refit at twice
    # gamma also when a candidate with less training error was passed over for failing the probe (the default since)
    "default with refit when passed over": ("cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0,
                                                          "refit_passed_over": True}),
    # nineteenth round (benchmarks/results/nineteenth_round/), from the eighteenth's choice: each base field's
    # reproduction matched onto at the demonstration's fractions of arc length instead of its instants (170.2
    # against 144.8), and halfway between the two (stopped after 5 motions, 3 of them worse), by warp options
    # align and arc_blend that were removed; the configurations ran at commits f447a8a and 7e59b9f
    # twentieth round (benchmarks/results/twentieth_round/), from the eighteenth's choice: every 20th point
    # matched (the twelfth round found every 5th worse than every 10th); 151.0 against 144.8, lost
    "default matching every 20th point": ("cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0,
                                                         "refit_passed_over": True, "sample_every": 20}),
    # twenty-first round (benchmarks/results/twenty_first_round/), from the eighteenth's choice: each matching
    # step's invertibility margin 0.05 (against 0.1), so that a step may move points farther; 160.8 against 144.8, lost
    "default with step margin 0.05": ("cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0,
                                                     "refit_passed_over": True, "margin": 0.05}),
    # after stop 33's rounding changes (benchmarks/results/baseline_stop33/ re-ran "default with refit when passed
    # over", the default): the cdsp fits' candidate K 6-14 (against 6, 8, 10), for the plain and the latent fields
    "default with K 6-14": ("cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0, "refit_passed_over": True},
                            {"n_components": [6, 8, 10, 12, 14]}),
    # the fit's own folds (--demonstrations all, an analysis: would a fit that picked these per motion by
    # leave-one-out on its own demonstrations get below Euclideanizing Flows?), with the default's refit rule
    **{f"default with gamma {g:g} and refit when passed over": (
        "cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0, "refit_passed_over": True},
        {"gamma": float(g)}) for g in (0.5, 0.25)},
    **{f"default with gamma {g:g} and K 6-14": (
        "cdsp-warp", {"trajectory_iterations": 50, "trajectory_weight": 10.0, "refit_passed_over": True},
        {"gamma": float(g), "n_components": [6, 8, 10, 12, 14]}) for g in (0.5, 0.25)},
    # cdsp-sd's second convex pass on the demonstrations' box + this much per side (0: none)
    **{f"cdsp-sd tight {m:g}": ("cdsp-sd", None, {"sd_options": {"tight_region_margin": float(m)}}) for m in (0, 0.5, 1)},
}  # fmt: skip


#: what --demonstrations splits: the holdout protocol's training demonstrations (choosing defaults), or
#: all 7 (protocol all's training set, which is also its test set: an analysis of a per-motion choice,
#: never a way to choose a default)
PROTOCOLS = {"holdout-training": "LASA holdout training demonstrations (first 4), leave one out",
             "all": "all LASA demonstrations (7), leave one out; all_sea: the fit on all 7 scored on them (protocol all)"}


def _fit(shape: str, name: str, demos: list, fold: str):
    method, options, *extra = CONFIGS[name]
    try:
        return cdsp.fit(demos, method=method, **({} if options is None else {"warp_options": options}),
                        **(extra[0] if extra else {}))
    except CdspError as exc:
        print(f"{shape:16s} {name:24s} {fold} failed: {exc}", flush=True)
        return None


def _sea(model, demos: list) -> float:
    if model is None:
        return float("inf")
    ev = evaluate_primitive(model, demos)
    return ev.sea if ev.converged else float("inf")


def run(shapes: list[str], configs: list[str], path: Path, demonstrations: str = "holdout-training") -> None:
    done = json.loads(path.read_text())["results"] if path.is_file() else []
    have = {(r["shape"], r["config"]) for r in done}
    rows = list(done)
    for shape in shapes:
        train = load_lasa(shape)
        if demonstrations == "holdout-training":
            train = train[:HOLDOUT_TRAIN]
        for name in configs:
            if (shape, name) in have:
                continue
            seas, fits = [], []
            for left in range(len(train)):
                rest = [dm for i, dm in enumerate(train) if i != left]
                tic = time.perf_counter()
                model = _fit(shape, name, rest, f"fold {left}")
                if model is not None:
                    fits.append(time.perf_counter() - tic)
                seas.append(_sea(model, [train[left]]))
            row = {"shape": shape, "config": name, "loo_sea": seas, "mean_loo_sea": float(np.mean(seas)), "fit_s": fits}
            if demonstrations == "all":
                row["all_sea"] = _sea(_fit(shape, name, train, "fit on all"), train)
            rows.append(row)
            print(f"{shape:16s} {name:24s} leave-one-out SEA {np.mean(seas):8.1f} mm^2"
                  + (f", protocol all {row['all_sea']:8.1f}" if "all_sea" in row else ""), flush=True)
            write_json_atomic({"protocol": PROTOCOLS[demonstrations],
                               "configs": {k: list(v) for k, v in CONFIGS.items()}, "results": rows}, path)  # fmt: skip


def own_folds_choice(folder: Path) -> dict:
    """Per motion, the configuration with the least mean leave-one-out SEA and its protocol-all SEA (rows with ``all_sea``)."""
    rows = [r for path in sorted(folder.glob("loo*.json")) for r in json.loads(path.read_text())["results"] if "all_sea" in r]
    out = {}
    for shape in sorted({r["shape"] for r in rows}):
        mine = {r["config"]: r for r in rows if r["shape"] == shape}
        chosen = min(mine, key=lambda name: mine[name]["mean_loo_sea"])
        out[shape] = {"chosen": chosen, "all_sea": mine[chosen]["all_sea"],
                      "configs": {name: {"mean_loo_sea": r["mean_loo_sea"], "all_sea": r["all_sea"]} for name, r in mine.items()}}
    return out


def summarize(folder: Path) -> dict:
    """The summary of every ``loo*.json`` in ``folder`` (one per process that shared the work)."""
    rows = [r for path in sorted(folder.glob("loo*.json")) for r in json.loads(path.read_text())["results"]]
    by_config: dict[str, dict[str, float]] = {}
    for r in rows:
        by_config.setdefault(r["config"], {})[r["shape"]] = r["mean_loo_sea"]
    # configurations compared on the motions they all have (one dropped early is reported on its own motions)
    most = max(len(v) for v in by_config.values())
    full = {name: v for name, v in by_config.items() if len(v) == most}
    shapes = sorted(set.intersection(*(set(v) for v in full.values())))
    out = {}
    for name, v in by_config.items():
        mine = shapes if name in full else sorted(v)
        out[name] = {"mean_loo_sea": statistics.mean(v[s] for s in mine), "motions": len(mine),
                     "median_fit_s": statistics.median(f for r in rows if r["config"] == name for f in r["fit_s"]),
                     "wins": sum(v[s] <= min(w[s] for w in full.values()) for s in mine) if name in full else None,
                     "median_loo_sea": statistics.median(v[s] for s in mine),
                     # folds whose reproduction did not end within 0.1 mm after 5x (scored inf)
                     "unconverged_folds": sum(sum(not np.isfinite(x) for x in r["loo_sea"]) for r in rows
                                              if r["config"] == name and r["shape"] in mine)}  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", default=None, help="LASA motions, comma-separated (default all 30)")
    parser.add_argument("--configs", default=",".join(CONFIGS), help=f"comma-separated, of {', '.join(CONFIGS)}")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/warp_selection"))
    parser.add_argument("--demonstrations", choices=sorted(PROTOCOLS), default="holdout-training",
                        help="what the folds split: the holdout protocol's training demonstrations (the default, to "
                             "choose settings), or all 7 (an analysis of choosing per motion; it reads every test "
                             "demonstration, so it never chooses a default)")
    parser.add_argument("--part", default="", help="suffix of this process's loo<part>.json (several may share --out)")
    parser.add_argument("--summarize", action="store_true", help="fit nothing: print and write the summary of --out")
    args = parser.parse_args(argv)
    path = args.out / f"loo{args.part}.json"
    if args.summarize:
        if not any(args.out.glob("loo*.json")):
            parser.error(f"no loo*.json in {args.out}: nothing to summarize (run the configurations into it first)")
        summary = summarize(args.out)
        for name, entry in sorted(summary.items(), key=lambda kv: kv[1]["mean_loo_sea"]):
            wins = "-" if entry["wins"] is None else entry["wins"]
            print(f"{name:24s} mean LOO SEA {entry['mean_loo_sea']:8.1f}  median {entry['median_loo_sea']:7.1f}  "
                  f"best on {wins}/{entry['motions']}  unconverged folds {entry['unconverged_folds']}  "
                  f"median fit {entry['median_fit_s']:.2f} s")  # fmt: skip
        if choice := own_folds_choice(args.out):
            print("per motion, chosen by its own leave-one-out folds:")
            for shape, entry in choice.items():
                print(f"  {shape:16s} {entry['chosen']:40s} protocol all SEA {entry['all_sea']:8.1f}")
            summary = {"configs": summary, "own_folds_choice": choice}
        write_json_atomic(summary, args.out / "summary.json")
        return 0
    configs = args.configs.split(",")
    if unknown := sorted(set(configs) - set(CONFIGS)):
        parser.error(f"unknown configuration(s) {unknown}; expected some of {', '.join(CONFIGS)}")
    if path.is_file() and (kept := json.loads(path.read_text()).get("protocol")) != PROTOCOLS[args.demonstrations]:
        # a run resumes from its file: folds of the other split would be taken for this one's
        parser.error(f"{path} holds folds of another split ({kept!r}); give --demonstrations to match it, "
                     "or another --out or --part")  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    run(resolve_shapes(args.shapes.split(",") if args.shapes else None), configs, path, args.demonstrations)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
