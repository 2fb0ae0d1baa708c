"""A 2,000,000-sample recording: read it with cdsp.recordings, fit it, report time and memory.

The recording is synthetic: one smooth 3-D motion (a shrinking helix with minimum-jerk timing,
ending at rest on its goal) sampled at 50 kHz for 40 s, written to a temporary CSV file
(``t,px,py,pz``) by a child process, so that this process's peak memory counts only reading
and fitting. The fit subsamples long demonstrations (``cdsp.learn.training_data.MAX_FIT_SAMPLES``)
and scores candidates on ``SCORING_POINTS`` points each, so it should take about as long as
a fit of a short recording. Target: the fit under 60 s on a 2-core machine.

    python benchmarks/long_recording.py --out benchmarks/results/long_recording.json

Writes a JSON file with the read and fit seconds, the peak memory (``ru_maxrss``) after each,
and the model's certificate. Wall times depend on the machine and its load (the file records
the load average).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

N_SAMPLES = 2_000_000
DURATION_S = 40.0
TARGET_FIT_S = 60.0
GOAL = np.array([0.6, -0.2, 0.3])  # [m]


def motion(n_samples: int = N_SAMPLES, duration: float = DURATION_S) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) [s] and positions (n, 3) [m] of the synthetic motion to :data:`GOAL`."""
    t = np.linspace(0.0, duration, n_samples)
    tau = t / duration
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # minimum-jerk progress, 0 -> 1 at rest on both ends
    radius, angle = 0.3 * (1.0 - s), 3.0 * np.pi * s
    x = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), 0.2 * (1.0 - s)]) + GOAL
    return t, x


def write_recording(path: Path) -> None:
    """Write the motion as a CSV file with a ``t,px,py,pz`` header."""
    t, x = motion()
    np.savetxt(path, np.column_stack([t, x]), delimiter=",", header="t,px,py,pz", comments="", fmt="%.9g")


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux reports kB


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "long_recording.json")
    parser.add_argument("--write-only", type=Path, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.write_only is not None:  # the child process
        write_recording(args.write_only)
        return 0

    import cdsp
    from cdsp.io import write_json_atomic
    from cdsp.learn.training_data import MAX_FIT_SAMPLES, SCORING_POINTS
    from cdsp.recordings import read_recording

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "long_recording.csv"
        tic = time.perf_counter()
        subprocess.run([sys.executable, __file__, "--write-only", str(path)], check=True)
        write_s = time.perf_counter() - tic
        size_mb = path.stat().st_size / 1e6
        baseline_mb = _peak_mb()
        print(f"wrote {N_SAMPLES} samples ({size_mb:.0f} MB CSV) in {write_s:.1f} s", flush=True)

        tic = time.perf_counter()
        demos, report = read_recording(path)
        read_s = time.perf_counter() - tic
        read_peak_mb = _peak_mb()
        print(f"read in {read_s:.2f} s (peak {read_peak_mb:.0f} MB)", flush=True)

    load_before = os.getloadavg()
    tic = time.perf_counter()
    model = cdsp.fit(demos, verbose=True)
    fit_s = time.perf_counter() - tic
    fit_peak_mb = _peak_mb()
    print(f"fit in {fit_s:.2f} s (peak {fit_peak_mb:.0f} MB), lmi max eig {model.certified_margin:.3g}", flush=True)

    info = model.info
    document = {
        "n_samples": N_SAMPLES,
        "duration_s": DURATION_S,
        "csv_mb": round(size_mb, 1),
        "write_s": write_s,
        "read_s": read_s,
        "fit_s": fit_s,
        "target_fit_s": TARGET_FIT_S,
        "fit_within_target": fit_s < TARGET_FIT_S,
        "peak_memory_mb": {"after_imports": baseline_mb, "after_read": read_peak_mb, "after_fit": fit_peak_mb},
        "fit_samples": {"used": info["n_fit_samples"], "max_per_demonstration": MAX_FIT_SAMPLES,
                        "scoring_points": SCORING_POINTS},  # fmt: skip
        "model": {
            "method": model.method,
            "n_components": model.n_components,
            "selected": info["selected"],
            "solver_status": info["solver_status"],
            "lmi_max_eig": model.certified_margin,
            "certified": bool(model.certified),
            "velocity_mse_scaled": info["velocity_mse_scaled"],
            "baseline_velocity_mse_scaled": info["baseline_velocity_mse_scaled"],
            "reproduction_sea_scaled": info["reproduction_sea_scaled"],
        },
        "machine": {"cpus": os.cpu_count(), "load_average_before_fit": list(load_before),
                    "python": platform.python_version(), "cdsp": cdsp.__version__},  # fmt: skip
    }
    write_json_atomic(document, args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
