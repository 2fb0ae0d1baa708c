"""``cdsp`` and ``cdsp-sd`` side by side on position datasets that are not LASA (2-D and 3-D).

As a new user would fit them: default options, every demonstration used for training and for
the reproductions (protocol "all"). Per dataset: the SEA of each method (data units², from
each demonstration's start, explicit Euler at the demonstration's mean dt), whether the
state-dependent candidate was selected, the demonstration starts inside the certified region
(out of all), whether a rollout left the region (RegionWarning), and the fit seconds.

The datasets: the three real robottasks recordings (positions in cm, 9 demonstrations of 1000
samples on a 10 s clock) in 3-D and projected on two axes, read from ``../shared/data/robottasks``
(skipped with a message when the folder is absent; the data is never copied into the project),
and synthetic 2-D / 3-D motions generated deterministically here (:func:`synthetic`).

    python benchmarks/sd_outside_lasa.py --out benchmarks/results/sd_outside_lasa

Writes OUT/results.json (atomically, after every dataset) and OUT/table.md.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import cdsp
from cdsp.bench.evaluation import evaluate_primitive
from cdsp.data.demonstration import Demonstration
from cdsp.exceptions import CdspError, RegionWarning
from cdsp.io import write_json_atomic

ROBOTTASKS = Path(__file__).resolve().parents[2] / "shared" / "data" / "robottasks"
#: name -> (task, position axes kept)
RECORDED = {
    "pouring 3-D": ("pouring", (0, 1, 2)),
    "openbox 3-D": ("openbox", (0, 1, 2)),
    "bottle2shelf 3-D": ("bottle2shelf", (0, 1, 2)),
    "pouring x-y": ("pouring", (0, 1)),
    "openbox x-y": ("openbox", (0, 1)),
    "bottle2shelf x-z": ("bottle2shelf", (0, 2)),
}
METHODS = ("cdsp", "cdsp-sd")


def recorded(task: str, axes: tuple[int, ...], folder: Path) -> list[Demonstration]:
    from cdsp.datasets.robottasks import load_robottasks

    return [Demonstration.from_positions(d.t, d.position[:, list(axes)], label=f"{task}[{i}]")
            for i, d in enumerate(load_robottasks(folder, task))]  # fmt: skip


def synthetic(name: str) -> list[Demonstration]:
    """Deterministic synthetic position demonstrations (metres, 2 s, 400 samples, 6 demonstrations).

    - ``swing 2-D``: each start swings away from the goal on a half loop before it returns
      (the motions cdsp-sd exists for);
    - ``spiral 2-D``: one and a half turns into the goal;
    - ``helix 3-D``: a descending helix of one turn onto the goal;
    - ``detour 3-D``: straight-ish approaches that rise over an obstacle and come down to the goal.
    """
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 2.0, 400)
    s = 0.5 - 0.5 * np.cos(np.pi * t / t[-1])  # smooth progress 0 -> 1
    demos = []
    for i in range(6):
        jitter = 1.0 + 0.08 * rng.standard_normal()
        phase = 0.25 * rng.standard_normal()
        if name == "swing 2-D":
            theta = (1 - s) * (np.pi + phase)
            r = 0.3 * jitter * (1 - s) * (1 + 1.2 * np.sin(np.pi * s))
            x = np.column_stack([r * np.cos(theta + 0.6 * i), r * np.sin(theta + 0.6 * i)])
        elif name == "spiral 2-D":
            theta = 3 * np.pi * (1 - s) + 0.4 * i + phase
            r = 0.25 * jitter * (1 - s)
            x = np.column_stack([r * np.cos(theta), r * np.sin(theta)])
        elif name == "helix 3-D":
            theta = 2 * np.pi * (1 - s) + 0.5 * i + phase
            r = 0.2 * jitter * (1 - s)
            x = np.column_stack([r * np.cos(theta), r * np.sin(theta), 0.3 * jitter * (1 - s)])
        elif name == "detour 3-D":
            angle = 0.5 * i + phase
            start = 0.4 * jitter * np.array([np.cos(angle), np.sin(angle), 0.2])
            x = (1 - s)[:, None] * start + np.column_stack([0 * s, 0 * s, 0.25 * np.sin(np.pi * s) ** 2])
        else:
            raise ValueError(name)
        demos.append(Demonstration.from_positions(t, x, label=f"{name}[{i}]"))
    return demos


SYNTHETIC = ("swing 2-D", "spiral 2-D", "helix 3-D", "detour 3-D")


def run_one(name: str, demos: list[Demonstration]) -> dict:
    row: dict = {"dataset": name, "dim": demos[0].dim, "n_demos": len(demos), "n_samples": demos[0].n_samples}
    for method in METHODS:
        tic = time.perf_counter()
        try:
            model = cdsp.fit(demos, method=method)
        except CdspError as exc:
            row[method] = {"error": f"{type(exc).__name__}: {exc}", "fit_s": time.perf_counter() - tic}
            continue
        fit_s = time.perf_counter() - tic
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RegionWarning)
            evaluation = evaluate_primitive(model, demos)
        entry = {"sea": evaluation.sea, "converged": evaluation.converged, "fit_s": fit_s,
                 "selected": model.info.get("selected")}  # fmt: skip
        if method == "cdsp-sd":
            starts = np.array([d.x[0] for d in demos])
            info = model.info
            entry.update(
                state_dependent=bool(info.get("state_dependent")),
                starts_in_region=int(np.sum(model.in_certified_region(starts))), n_starts=len(demos),
                region=model.certified_region.describe(), scope=model.certified_region.scope,
                region_warnings=sum(issubclass(w.category, RegionWarning) for w in caught),
                selection=info.get("selection"),
            )  # fmt: skip
        row[method] = entry
    return row


def table(rows: list[dict]) -> str:
    lines = ["| dataset | d | SEA cdsp | SEA cdsp-sd | SD selected | starts in region | region | fit s cdsp / cdsp-sd |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in rows:
        c, s = r["cdsp"], r["cdsp-sd"]
        if "error" in c or "error" in s:
            lines.append(f"| {r['dataset']} | {r['dim']} | {c.get('error', round(c.get('sea', 0), 2))} | "
                         f"{s.get('error', '')} | | | | |")  # fmt: skip
            continue
        lines.append(
            f"| {r['dataset']} | {r['dim']} | {c['sea']:.3g} | {s['sea']:.3g} | {'yes' if s['state_dependent'] else 'no'} | "
            f"{s['starts_in_region']}/{s['n_starts']} | {s['scope']} | {c['fit_s']:.1f} / {s['fit_s']:.1f} |"
        )
    ok = [r for r in rows if "error" not in r["cdsp-sd"]]
    if ok:
        fits = [r["cdsp-sd"]["fit_s"] for r in ok]
        lines.append("")
        lines.append(f"cdsp-sd: state-dependent selected on {sum(r['cdsp-sd']['state_dependent'] for r in ok)} of "
                     f"{len(ok)} datasets; starts inside the certified region "
                     f"{sum(r['cdsp-sd']['starts_in_region'] for r in ok)}/{sum(r['cdsp-sd']['n_starts'] for r in ok)}; "
                     f"fit median {statistics.median(fits):.1f} s, max {max(fits):.1f} s.")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/sd_outside_lasa"))
    parser.add_argument("--data", type=Path, default=ROBOTTASKS, help="the robottasks folder (default ../shared/data/robottasks)")
    parser.add_argument("--only", default="", help="comma-separated dataset names (default: all)")
    args = parser.parse_args(argv)
    datasets: list[tuple[str, object]] = []
    if args.data.is_dir():
        datasets += [(name, (task, axes)) for name, (task, axes) in RECORDED.items()]
    else:
        print(f"{args.data}: no robottasks folder, the recorded datasets are skipped", file=sys.stderr)
    datasets += [(name, None) for name in SYNTHETIC]
    if args.only:
        wanted = set(args.only.split(","))
        datasets = [d for d in datasets if d[0] in wanted]
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    started = time.perf_counter()
    for name, source in datasets:
        demos = recorded(*source, args.data) if source else synthetic(name)
        rows.append(run_one(name, demos))
        r = rows[-1]
        print(f"{name}: " + "; ".join(f"{m} " + (r[m].get("error") or f"SEA {r[m]['sea']:.4g} fit {r[m]['fit_s']:.1f} s "
                                                  f"{r[m]['selected']}") for m in METHODS), flush=True)  # fmt: skip
        write_json_atomic({"benchmark": "cdsp vs cdsp-sd outside LASA (protocol all, default options)",
                           "units": "SEA in data units^2 (robottasks: cm^2; synthetic: m^2)", "results": rows,
                           "wall_s": time.perf_counter() - started, "cdsp_version": cdsp.__version__},
                          args.out / "results.json")  # fmt: skip
    (args.out / "table.md").write_text(table(rows), encoding="utf-8")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
