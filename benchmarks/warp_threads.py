"""cdsp-warp's fit time with its two base fields in two threads against one after the other, beside cdsp.

On each LASA motion (protocol all: the 7 demonstrations), ``cdsp.fit(method="cdsp-warp")`` with
warp option ``threads`` 1 and 2, in alternating order from motion to motion, and plain ``cdsp``
as the reference. The two cdsp-warp fits must give the same model (the whole
model file apart from its timings, which do not record ``threads``), or the script fails. Every fit runs with one
BLAS thread, as in the benchmarks (``cdsp.bench.runner.single_blas_thread``). Writes per-motion times,
medians and the median of the per-motion ratios.

    python benchmarks/warp_threads.py --out benchmarks/results/warp_threads.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

import cdsp
from cdsp.bench.journal import without_timing
from cdsp.bench.runner import single_blas_thread
from cdsp.datasets.lasa import LASA_SHAPES, load_lasa
from cdsp.io import write_json_atomic


def _timed_fit(demos, method: str, **kwargs):
    tic = time.perf_counter()
    model = cdsp.fit(demos, method=method, **kwargs)
    return model, time.perf_counter() - tic


def _same_model(a, b) -> bool:
    """Whether two models' files are the same, in the same order, apart from timings (the files do not record ``threads``)."""
    return json.dumps(without_timing(a.to_dict())) == json.dumps(without_timing(b.to_dict()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/warp_threads.json"))
    parser.add_argument("--shapes", default=",".join(LASA_SHAPES), help="comma-separated LASA motions (default: all 30)")
    args = parser.parse_args()
    shapes = [s for s in args.shapes.split(",") if s]
    started = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    with single_blas_thread():  # as the benchmarks run every fit (IPOPT's own OpenBLAS included)
        rows = _run(shapes)
    _write(rows, args.out, started)


def _run(shapes: list[str]) -> list[dict]:
    _timed_fit(load_lasa(shapes[0]), "cdsp-warp")  # builds the solvers once, as a benchmark's first fit does
    rows = []
    for i, shape in enumerate(shapes):
        demos = load_lasa(shape)
        seconds, models = {}, {}
        for threads in (1, 2) if i % 2 == 0 else (2, 1):
            models[threads], seconds[threads] = _timed_fit(demos, "cdsp-warp", warp_options={"threads": threads})
        if not _same_model(models[1], models[2]):
            raise SystemExit(f"{shape}: the fits with 1 and 2 threads differ")
        _, cdsp_s = _timed_fit(demos, "cdsp")
        rows.append({"shape": shape, "cdsp_s": cdsp_s, "warp_1_thread_s": seconds[1], "warp_2_threads_s": seconds[2],
                     "ratio": seconds[2] / seconds[1]})  # fmt: skip
        print(f"{shape:18s} cdsp {cdsp_s:5.2f} s  cdsp-warp 1 thread {seconds[1]:5.2f} s, 2 threads {seconds[2]:5.2f} s",
              flush=True)  # fmt: skip
    return rows


def _write(rows: list[dict], out: Path, started: str) -> None:
    def median(key: str) -> float:
        return float(np.median([r[key] for r in rows]))

    summary = {"median_cdsp_s": median("cdsp_s"), "median_warp_1_thread_s": median("warp_1_thread_s"),
               "median_warp_2_threads_s": median("warp_2_threads_s"), "median_ratio": median("ratio"),
               "max_warp_1_thread_s": max(r["warp_1_thread_s"] for r in rows),
               "max_warp_2_threads_s": max(r["warp_2_threads_s"] for r in rows), "same_models": True}  # fmt: skip
    write_json_atomic({"summary": summary, "motions": rows, "cpus": os.cpu_count(),
                       "machine": platform.processor() or platform.machine(),
                       "started": started, "finished": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}, out)  # fmt: skip
    print(f"median: cdsp {summary['median_cdsp_s']:.2f} s, cdsp-warp {summary['median_warp_1_thread_s']:.2f} s "
          f"(1 thread) and {summary['median_warp_2_threads_s']:.2f} s (2 threads), ratio {summary['median_ratio']:.2f}; "
          f"wrote {out}")  # fmt: skip


if __name__ == "__main__":
    main()
