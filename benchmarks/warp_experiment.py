"""Experiment for issue 20 (certified accuracy): contraction in warped coordinates, by greedy
diffeomorphic matching.

The field is ``xdot = J_phi(x)^-1 f(phi(x))``: ``f`` a cdsp model (constant metric M, LMIs
checked by its constructor) fitted on the demonstrations mapped by ``phi``, and ``phi`` a
composition of Gaussian-weighted translations ``x -> x + exp(-|x - c|^2 / rho^2) v``. Each
translation is a diffeomorphism of R^d when ``|v| sqrt(2) exp(-1/2) / rho < 1`` (its Jacobian
``I + v grad^T`` then has determinant >= 1 - that number), so ``phi`` is one, and ``f``
contracting in M makes the field contracting in ``J_phi^T M J_phi`` everywhere: a global
certificate whose every part is a number that can be re-checked. ``phi`` is built greedily
(Perrin and Schlehuber-Caissier, 2016): at each step the worst-matched point is moved part of the
way to its target, with the radius that lowers the total mismatch most, above the
invertibility bound.

Variants (what ``phi`` maps onto what):
- ``cdsp``: no warp (the baseline, fitted in the same run);
- ``lines``: every demonstration onto the straight line from its start to the goal, at the
  same fraction of arc length;
- ``lines-mean``: the mean demonstration onto its line (one warp for all demonstrations);
- ``reproduction``: every demonstration onto the reproduction, from its start, of the cdsp
  model fitted on the raw demonstrations (so that the warped model retraces the demonstrations);
- ``lines+reproduction``, ``reproduction+reproduction``: that model, corrected the same way (a
  second warp maps the demonstrations onto that model's reproductions; the latent cdsp model is
  fitted anew in the composed coordinates).

This is a research script, not a method of the library: it writes JSON for docs/certified_accuracy.md.

    python benchmarks/warp_experiment.py --variants lines,reproduction --out benchmarks/results/warp_experiment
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
from cdsp.data.demonstration import Demonstration
from cdsp.datasets.lasa import load_lasa, resolve_shapes
from cdsp.exceptions import CdspError
from cdsp.io import write_json_atomic

#: sqrt(2) exp(-1/2): the largest |grad exp(-|x|^2 / rho^2)| times rho.
_SLOPE = np.sqrt(2.0) * np.exp(-0.5)

VARIANTS = ("cdsp", "lines", "lines-mean", "reproduction", "lines+reproduction", "reproduction+reproduction")


class Warp:
    """``phi`` as a list of Gaussian-weighted translations (centres c, vectors v, radii rho)."""

    def __init__(self, dim: int) -> None:
        self.c = np.zeros((0, dim))
        self.v = np.zeros((0, dim))
        self.rho = np.zeros(0)

    def append(self, c: np.ndarray, v: np.ndarray, rho: float) -> None:
        self.c, self.v, self.rho = np.vstack([self.c, c]), np.vstack([self.v, v]), np.append(self.rho, rho)

    def then(self, other: Warp) -> Warp:
        """``other`` after ``self`` (this warp's steps, then ``other``'s)."""
        both = Warp(self.c.shape[1])
        both.c, both.v, both.rho = np.vstack([self.c, other.c]), np.vstack([self.v, other.v]), np.concatenate([self.rho, other.rho])
        return both

    def invertibility_margin(self) -> float:
        """1 - the largest |v| |grad k| of a step: > 0 makes every step (so phi) a diffeomorphism."""
        return float(1.0 - (np.linalg.norm(self.v, axis=1) * _SLOPE / self.rho).max(initial=0.0))

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """phi(x) and its Jacobian for states of shape (..., d)."""
        x = np.array(x, dtype=float)
        jac = np.broadcast_to(np.eye(x.shape[-1]), (*x.shape, x.shape[-1])).copy()
        for c, v, rho in zip(self.c, self.v, self.rho, strict=True):
            k = np.exp(-np.sum((x - c) ** 2, axis=-1) / rho**2)
            grad = (-2.0 / rho**2) * k[..., None] * (x - c)
            jac = (np.eye(x.shape[-1]) + v[:, None] * grad[..., None, :]) @ jac
            x = x + k[..., None] * v
        return x, jac


def _step(x: np.ndarray, c: np.ndarray, v: np.ndarray, rho: float) -> np.ndarray:
    return x + np.exp(-np.sum((x - c) ** 2, axis=-1) / rho**2)[..., None] * v


def match(source: np.ndarray, target: np.ndarray, *, steps: int, top: int, betas: tuple[float, ...],
          rho_floor: float, margin: float = 0.1) -> Warp:  # fmt: skip
    """Greedy matching of ``source`` points onto ``target`` points (both normalised, shape (n, d))."""
    warp, current = Warp(source.shape[1]), source.copy()
    for _ in range(steps):
        residual = target - current
        errors = np.sum(residual**2, axis=1)
        best_error, best = errors.sum(), None
        for p in np.argsort(errors)[::-1][:top]:
            for beta in betas:
                v = beta * residual[p]
                rho_min = max(np.linalg.norm(v) * _SLOPE / (1.0 - margin), rho_floor)
                for rho in np.geomspace(rho_min, max(2.0, 1.01 * rho_min), 16):
                    error = np.sum((target - _step(current, current[p], v, rho)) ** 2)
                    if error < best_error:
                        best_error, best = error, (current[p].copy(), v, rho)
        if best is None:
            break  # no step lowers the mismatch
        warp.append(*best)
        current = _step(current, *best)
    return warp


def _line(z: np.ndarray) -> np.ndarray:
    """The straight line from z[0] to 0, at each sample's fraction of the path's arc length."""
    lengths = np.linalg.norm(np.diff(z, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(lengths)]) / lengths.sum()
    return z[0] * (1.0 - s)[:, None]


class WarpedModel:
    """``xdot = J_phi(z)^-1 f(goal + L (phi(z) - phi(0)))`` with ``z = (x - goal) / L``."""

    def __init__(self, warp: Warp, latent: cdsp.PositionPrimitive, goal: np.ndarray, length: float) -> None:
        self.warp, self.latent, self.goal, self.length = warp, latent, goal, length
        self.origin = warp(np.zeros(goal.size))[0]

    def velocity(self, x: np.ndarray) -> np.ndarray:
        y, jac = self.warp((np.atleast_2d(x) - self.goal) / self.length)
        ydot = self.latent.velocity(self.goal + self.length * (y - self.origin))
        return np.linalg.solve(jac, ydot[..., None])[..., 0]

    def rollout(self, x0: np.ndarray, dt: float, n_steps: int) -> object:
        """Explicit Euler from x0 of shape (d,) or (p, d) (p starts at once)."""
        x = np.empty((n_steps + 1, *np.shape(x0)))
        x[0] = x0
        for i in range(n_steps):
            x[i + 1] = x[i] + dt * self.velocity(x[i]).reshape(np.shape(x0))
        return argparse.Namespace(x=x)


def reproduction_targets(model: object, demos: list[Demonstration], goal: np.ndarray, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Matching points: every 10th sample of each demonstration, and of ``model``'s reproduction from its start."""
    repros = [model.rollout(dm.x[0], dm.mean_dt, dm.n_samples - 1).x for dm in demos]
    origin = np.zeros((1, goal.size))
    source = np.concatenate([((dm.x - goal) / length)[::10] for dm in demos] + [origin])
    target = np.concatenate([((r - goal) / length)[::10] for r in repros] + [origin])
    return source, target


def fit_warped(demos: list[Demonstration], variant: str) -> tuple[WarpedModel, dict]:
    goal = demos[0].x[-1]
    length = max(float(np.max(np.linalg.norm(dm.x - goal, axis=1))) for dm in demos)
    zs = [(dm.x - goal) / length for dm in demos]
    origin = np.zeros((1, goal.size))
    if variant == "cdsp":  # the baseline: no warp
        model = cdsp.fit(demos, method="cdsp")
        return model, {"warp_steps": 0, "invertibility_margin": 1.0, "latent_components": model.n_components,
                       "latent_certified_margin": model.certified_margin}  # fmt: skip
    first = None
    correct = {"steps": 100, "top": 5, "betas": (0.1, 0.25, 0.5, 0.8, 1.0), "rho_floor": 0.0}
    if variant.endswith("+reproduction"):
        first, _ = fit_warped(demos, variant.removesuffix("+reproduction"))
        source, target = reproduction_targets(first, demos, goal, length)
        options = correct
    elif variant == "reproduction":
        source, target = reproduction_targets(cdsp.fit(demos, method="cdsp"), demos, goal, length)
        options = correct
    elif variant == "lines":
        source = np.concatenate([z[::10] for z in zs] + [origin])
        target = np.concatenate([_line(z)[::10] for z in zs] + [origin])
        options = {"steps": 150, "top": 1, "betas": (0.5, 0.8, 1.0), "rho_floor": 0.0}
    elif variant == "lines-mean":
        n = min(len(z) for z in zs)
        mean = np.mean([z[np.linspace(0, len(z) - 1, n).round().astype(int)] for z in zs], axis=0)
        source, target = np.concatenate([mean[::5], origin]), np.concatenate([_line(mean)[::5], origin])
        options = {"steps": 150, "top": 5, "betas": (0.1, 0.25, 0.5, 0.8, 1.0), "rho_floor": 0.05}
    else:
        raise ValueError(variant)
    warp = match(source, target, **options)
    if first is not None:  # the correction first, then the first model's warp; the latent model is fitted anew
        warp = warp.then(first.warp)
    origin_y = warp(np.zeros(goal.size))[0]
    warped = []
    for dm, z in zip(demos, zs, strict=True):
        y, jac = warp(z)
        ydot = (jac @ (dm.xdot / length)[..., None])[..., 0]
        warped.append(Demonstration(dm.t, goal + length * (y - origin_y), length * ydot, goal=goal, check_velocities=False))
    latent = cdsp.fit(warped, method="cdsp")
    info = {"warp_steps": len(warp.rho), "invertibility_margin": warp.invertibility_margin(),
            "latent_components": latent.n_components, "latent_certified_margin": latent.certified_margin}  # fmt: skip
    return WarpedModel(warp, latent, goal, length), info


#: Euclideanizing Flows' SEA on its twelve motions [mm^2] (docs/benchmarks.md).
EUCLIDEANIZING_FLOWS = {"Angle": 124.0, "CShape": 162.2, "GShape": 189.0, "JShape": 82.6, "Khamesh": 70.6,
                        "Leaf_2": 117.2, "Multi_Models_3": 45.1, "Sharpc": 119.8, "Snake": 140.0, "Sshape": 166.5,
                        "WShape": 154.1, "Worm": 32.7}  # fmt: skip


def summarize(folder: Path, protocol: str, gmr_results: Path | None) -> tuple[str, dict]:
    """A markdown table per motion and the summary of every variant and of the best certified choice.

    The best certified candidate of a motion is the one with the least SEA on its training
    demonstrations (``train_sea``), as cdsp's fit chooses among its K candidates."""
    rows: dict[str, dict[str, dict]] = {}
    for path in sorted(folder.glob("results_*.json")):
        if path.name.endswith("_holdout.json") != (protocol == "holdout"):
            continue
        for r in json.loads(path.read_text())["results"]:
            if "sea" in r:
                rows.setdefault(r["variant"], {})[r["shape"]] = {**r, "train_sea": r.get("train_sea", r["sea"])}
    variants = [v for v in VARIANTS if v in rows]
    shapes = [s for s in resolve_shapes(None) if all(s in rows[v] for v in variants)]
    gmr = {}
    if gmr_results is not None and gmr_results.is_file():
        gmr = {r["shape"]: r["sea"] for r in json.loads(gmr_results.read_text())["results"] if r["method"] == "gmr" and "sea" in r}
    best = {s: min((rows[v][s] for v in variants), key=lambda r: r["train_sea"]) for s in shapes}
    anchors = EUCLIDEANIZING_FLOWS if protocol == "all" else {}  # its figures are of protocol all
    lines = ["| motion | " + " | ".join(variants) + " | best certified | GMR | Euclideanizing Flows |",
             "| --- " * (len(variants) + 4) + "|"]
    for s in shapes:
        cells = [f"{rows[v][s]['sea']:.0f}{'' if rows[v][s]['converged'] else '*'}" for v in variants]
        ef = anchors.get(s)
        gmr_cell = f"{gmr[s]:.0f}" if s in gmr else "-"
        ef_cell = f"{ef:.0f}" if ef is not None else "-"
        lines.append(f"| {s} | {' | '.join(cells)} | {best[s]['sea']:.0f} ({best[s]['variant']}) | {gmr_cell} | {ef_cell} |")
    def stats(chosen: dict[str, dict]) -> dict:
        ef = [s for s in anchors if s in chosen]
        return {"mean_sea": statistics.mean(r["sea"] for r in chosen.values()),
                "mean_dtwd": statistics.mean(r["dtwd"] for r in chosen.values()),
                "converged": sum(r["converged"] for r in chosen.values()), "motions": len(chosen),
                "mean_sea_ef12": statistics.mean(chosen[s]["sea"] for s in ef) if ef else None,
                "below_ef": sorted(s for s in ef if chosen[s]["sea"] < anchors[s]),
                "median_fit_s": statistics.median(r["fit_s"] for r in chosen.values()),
                "max_fit_s": max(r["fit_s"] for r in chosen.values())}  # fmt: skip
    summary = {v: stats({s: rows[v][s] for s in shapes}) for v in variants}
    summary["best certified"] = {**stats(best), "chosen": {v: sum(best[s]["variant"] == v for s in shapes) for v in variants},
                                 "fit_s_all_variants_median": statistics.median(sum(rows[v][s]["fit_s"] for v in variants) for s in shapes)}  # fmt: skip
    if gmr:
        summary["gmr"] = {"mean_sea": statistics.mean(gmr[s] for s in shapes)}
    return "\n".join(lines), summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--shapes", default=None, help="LASA motions, comma-separated (default all 30)")
    parser.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of {', '.join(VARIANTS)}")
    parser.add_argument("--protocol", choices=("all", "holdout"), default="all",
                        help="all: train and test on the 7 demonstrations; holdout: train on the first 4, test on the rest")
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/warp_experiment"))
    parser.add_argument("--summarize", action="store_true",
                        help="fit nothing: print the tables of the runs in --out and write summary[_holdout].json there")
    args = parser.parse_args(argv)
    if args.summarize:
        reference = Path(__file__).parent / "results" / ("lasa_all" if args.protocol == "all" else "lasa_holdout") / "results.json"
        table, summary = summarize(args.out, args.protocol, reference)
        print(table)
        print(json.dumps(summary, indent=1))
        write_json_atomic(summary, args.out / f"summary{'' if args.protocol == 'all' else '_holdout'}.json")
        return 0
    variants = args.variants.split(",")
    if unknown := sorted(set(variants) - set(VARIANTS)):
        parser.error(f"unknown variant(s) {unknown}; expected some of {', '.join(VARIANTS)}")
    shapes = resolve_shapes(args.shapes.split(",") if args.shapes else None)
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"results_{'_'.join(variants)}{'' if args.protocol == 'all' else '_holdout'}.json"
    rows: list[dict] = []
    for shape in shapes:
        demos = load_lasa(shape)
        train, test = (demos, demos) if args.protocol == "all" else (demos[:HOLDOUT_TRAIN], demos[HOLDOUT_TRAIN:])
        for variant in variants:
            tic = time.perf_counter()
            try:
                model, info = fit_warped(train, variant)
            except CdspError as exc:
                rows.append({"shape": shape, "variant": variant, "error": str(exc)})
                print(f"{shape:16s} {variant:12s} failed: {exc}", flush=True)
                continue
            fit_s = time.perf_counter() - tic
            ev = evaluate_primitive(model, test)
            # the training demonstrations' SEA: what a fit may select by (protocol all: the same as sea)
            train_sea = ev.sea if args.protocol == "all" else evaluate_primitive(model, train, horizon=1).sea
            rows.append({"shape": shape, "variant": variant, "protocol": args.protocol, "train_sea": train_sea, "sea": ev.sea, "dtwd": ev.dtwd, "vrmse": ev.vrmse,
                         "final_dist_max": ev.final_dist_max, "converged": ev.converged, "fit_s": fit_s, **info})  # fmt: skip
            print(f"{shape:16s} {variant:12s} SEA {ev.sea:7.1f} mm^2  DTWD {ev.dtwd:7.1f} mm  final {ev.final_dist_max:.1e} mm"
                  f"  fit {fit_s:5.2f} s  steps {info['warp_steps']}", flush=True)  # fmt: skip
            summary = {}
            for v in variants:
                done = [r for r in rows if r["variant"] == v and "sea" in r]
                if done:
                    summary[v] = {"n": len(done), "mean_sea": statistics.mean(r["sea"] for r in done),
                                  "mean_dtwd": statistics.mean(r["dtwd"] for r in done),
                                  "converged": sum(r["converged"] for r in done),
                                  "median_fit_s": statistics.median(r["fit_s"] for r in done)}  # fmt: skip
            write_json_atomic({"protocol": args.protocol, "variants": variants, "shapes": shapes, "results": rows, "summary": summary}, path)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
