"""Every robot demo on every arm, with its shipped data and with each shared recording: converged, errors, limits, placement.

The matrix of issue 18 ("Robots beyond Baxter"): the demos ``draw`` (LASA Sshape), ``pour``,
``pick_and_place`` and ``insert_wire`` (their shipped synthetic recordings, and ``--data`` on each
``../shared/data/robottasks/*.npy``) on Baxter's right and left arms, the Franka Panda and the
UR5. Each case is ``cdsp demo DEMO --robot ROBOT [--arm left] --no-html [--fast] [--data FILE]``,
run in this process through ``cdsp.cli.main``; what the demo played (its
``robots.scenarios.DemoResult``) and the placement it chose (``robots.placement.PlacementReport``)
are recorded on the way (the demos return exit codes only).

    python benchmarks/robot_demos.py                        # every case, the demos' default fits
    python benchmarks/robot_demos.py --fast                 # quick fits (one K, no refinement): what the slow test runs
    python benchmarks/robot_demos.py --arms panda --demos pour --out /tmp/pour.json

A case is ``OK`` when every run (plain, push, goal change) converged within 5 mm and 0.02 rad
with every joint position and velocity limit kept at every tick; ``explained`` when the
placement refused it (exit 2: no placement of the recordings passed the check; the message
says why); else ``FAILED``. Writes ``benchmarks/results/robot_demos.json`` after every case (per
case: the command, exit code, the converged flag, final position and orientation errors, status
and limit violations of every run, the placement chosen or the refusal, the median control tick)
and prints a markdown table. Without ``../shared/data/robottasks`` only the shipped data runs (said
so). Exit code 0 when every case is OK or explained, 1 otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import os
import platform
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # python benchmarks/robot_demos.py from anywhere
    sys.path.insert(0, str(ROOT))

from cdsp.io import write_json_atomic  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tick_timing import busiest_processes  # noqa: E402

#: The shared real recordings (``--data``), next to the repository.
SHARED = ROOT.parent / "shared" / "data" / "robottasks"
#: ``(--robot, --arm)`` of every supported arm.
ARMS = (("baxter", "right"), ("baxter", "left"), ("panda", None), ("ur5", None))
DEMOS = ("draw", "pour", "pick_and_place", "insert_wire")
#: A run converged: within these of its goal [m], [rad] (and every limit kept).
POSITION_TOL, ORIENTATION_TOL = 5e-3, 0.02
DEFAULT_OUT = ROOT / "benchmarks" / "results" / "robot_demos.json"


@dataclasses.dataclass(frozen=True)
class Case:
    """One demo on one arm with one data set (``data`` None: the demo's shipped data)."""

    robot: str
    side: str | None
    demo: str
    data: Path | None = None

    @property
    def arm(self) -> str:
        """The arm's name (``baxter_right``, ``panda``, ...)."""
        return f"{self.robot}_{self.side}" if self.robot == "baxter" else self.robot

    @property
    def data_name(self) -> str:
        """``shipped`` (LASA Sshape for draw) or the recording's file name."""
        if self.data is not None:
            return self.data.name
        return "shipped (LASA Sshape)" if self.demo == "draw" else "shipped (synthetic)"

    def argv(self, fast: bool) -> list[str]:
        """The ``cdsp`` command line of this case."""
        argv = ["demo", self.demo, "--robot", self.robot]
        if self.robot == "baxter" and self.side == "left":
            argv += ["--arm", "left"]
        argv += ["--no-html"] + (["--fast"] if fast else [])
        return argv + (["--data", str(self.data)] if self.data is not None else [])


def shared_recordings(folder: Path = SHARED) -> list[Path]:
    """The ``*.npy`` recordings of ``folder`` (empty when it is absent)."""
    return sorted(folder.glob("*.npy")) if folder.is_dir() else []


def cases(folder: Path = SHARED, arms: Sequence[tuple[str, str | None]] = ARMS, demos: Sequence[str] = DEMOS) -> list[Case]:
    """The matrix: every arm x every demo x (shipped data + each recording of ``folder`` for the pose demos)."""
    recordings = shared_recordings(folder)
    out = []
    for robot, side in arms:
        for demo in demos:
            out.append(Case(robot, side, demo))
            if demo != "draw":
                out.extend(Case(robot, side, demo, path) for path in recordings)
    return out


@contextlib.contextmanager
def _recorded() -> Iterator[dict[str, list]]:
    """Record every ``run_demo`` result and ``place`` report the demos make (the demos return exit codes only)."""
    import robots.demos.draw as draw
    import robots.demos.pose_task as pose_task

    seen: dict[str, list] = {"results": [], "placements": []}
    run_demo, place = pose_task.run_demo, pose_task.place

    def recording_run_demo(*args: Any, **kwargs: Any) -> Any:
        result = run_demo(*args, **kwargs)
        seen["results"].append(result)
        return result

    def recording_place(*args: Any, **kwargs: Any) -> Any:
        report = place(*args, **kwargs)
        seen["placements"].append(report)
        return report

    with (mock.patch.object(pose_task, "run_demo", recording_run_demo), mock.patch.object(draw, "run_demo", recording_run_demo),
          mock.patch.object(pose_task, "place", recording_place)):  # fmt: skip
        yield seen


def _run_record(report: Any) -> dict[str, Any]:
    broken = report.limit_violations()
    converged = (report.converged and not broken and report.final_position_error <= POSITION_TOL
                 and report.final_orientation_error <= ORIENTATION_TOL)  # fmt: skip
    return {
        "converged": bool(converged),
        "status": report.status,
        "final_position_error_mm": 1e3 * float(report.final_position_error),
        "final_orientation_error_rad": float(report.final_orientation_error),
        "limit_violations": broken,
        "duration_s": float(report.duration),
        "events": list(report.events),
        "message": report.message,
    }


def _placement_record(report: Any) -> dict[str, Any]:
    learned = sum(n for why, n in report.rejected.items() if "learned reproduction" in why)
    return {
        "mode": report.mode,
        "reachable": bool(report.reachable),
        "spec": report.placement.spec(),
        "description": report.placement.describe(),
        "reason": report.reason,
        "tried": int(report.tried),
        "rejected": dict(report.rejected),
        "rejected_by_learned_reproductions": int(learned),
        "runs_reachable": report.runs_reachable,
        "notes": list(report.notes),
        "units_hint": report.units_hint,
        "min_margin_rad": None if not np.isfinite(report.min_margin) else float(report.min_margin),
    }


def run_case(case: Case, fast: bool) -> dict[str, Any]:
    """Run one case in this process; returns its JSON-able record (``verdict``: OK, explained or FAILED)."""
    from cdsp.cli import main

    argv = case.argv(fast)
    out, err = io.StringIO(), io.StringIO()
    tic = time.perf_counter()
    with _recorded() as seen, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    seconds = time.perf_counter() - tic
    record: dict[str, Any] = {"arm": case.arm, "demo": case.demo, "data": case.data_name, "command": "cdsp " + " ".join(argv),
                              "exit_code": int(code), "wall_s": seconds}  # fmt: skip
    placements = seen["placements"]
    record["placement"] = _placement_record(placements[-1]) if placements else None
    placed_line = next((line for line in out.getvalue().splitlines() if "(placed in the workspace of" in line), None)
    record["placed"] = placed_line.split("(placed in the workspace of", 1)[1].split(": ", 1)[-1].rstrip(")") if placed_line else None
    errors = [line for line in err.getvalue().splitlines() if line.startswith(("error:", "cdsp demo: error:"))]
    record["error"] = errors[-1] if errors else None
    if seen["results"]:
        result = seen["results"][-1]
        record["runs"] = {name: _run_record(report) for name, report in result.reports.items()}
        ticks = np.concatenate([report.tick_seconds for report in result.reports.values()])
        record["tick_median_us"] = float(np.median(ticks) * 1e6)
    else:
        record["runs"], record["tick_median_us"] = {}, None
    record["verdict"] = verdict(record)
    return record


def verdict(record: dict[str, Any]) -> str:
    """``OK`` (every run converged, limits kept), ``explained`` (the placement refused the case, exit 2), else ``FAILED``."""
    runs = record["runs"]
    if record["exit_code"] == 0 and len(runs) == 3 and all(run["converged"] for run in runs.values()):
        return "OK"
    placement = record["placement"]
    refused = record["exit_code"] == 2 and placement is not None and not placement["reachable"] and not runs
    return "explained" if refused and record["error"] and "cannot" in record["error"] else "FAILED"


def _run_cell(run: dict[str, Any] | None) -> str:
    if run is None:
        return "-"
    text = f"{run['final_position_error_mm']:.2f} mm, {run['final_orientation_error_rad']:.4f} rad"
    if not run["converged"]:
        text = f"**{run['status']}** {text}"
    return text + ("" if not run["limit_violations"] else " **limits broken**")


def table(records: Sequence[dict[str, Any]]) -> str:
    """The markdown table arm x demo x data."""
    lines = ["| arm | demo | data | placement | playback | push | goal change | limits | tick median | result |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]  # fmt: skip
    for r in records:
        placement = r["placement"]
        if placement is None:
            where = r["placed"] or "-"
        elif placement["reachable"]:
            where = f"`--place {placement['spec']}`"
            if placement["rejected_by_learned_reproductions"]:
                where += f" (re-placed: {placement['rejected_by_learned_reproductions']} rejected by the learned reproductions)"
        else:
            where = f"none of {placement['tried']} candidates passed"
        runs = r["runs"]
        cells = [_run_cell(runs.get(name)) for name in ("playback", "push", "goal_change")]
        tick = "-" if r["tick_median_us"] is None else f"{r['tick_median_us']:.0f} us"
        limits = "-" if not runs else ("kept" if not any(run["limit_violations"] for run in runs.values()) else "**broken**")
        result = r["verdict"] if r["verdict"] != "explained" else f"explained: {r['error']}"
        lines.append(f"| {r['arm']} | {r['demo']} | {r['data']} | {where} | {' | '.join(cells)} | {limits} | {tick} | {result} |")
    return "\n".join(lines)


def _commit() -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    head = done.stdout.strip() or None
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True, timeout=10, check=False).stdout.strip()  # fmt: skip
    return None if head is None else head + (" with uncommitted changes" if dirty else "")


def _arms(text: str) -> list[tuple[str, str | None]]:
    names = {"baxter_right": ("baxter", "right"), "baxter_left": ("baxter", "left"), "panda": ("panda", None), "ur5": ("ur5", None)}
    chosen = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [name for name in chosen if name not in names]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"unknown arm {', '.join(unknown) or text!r}; choose from {', '.join(names)}")
    return [names[name] for name in chosen]


def _demos(text: str) -> list[str]:
    chosen = [part.strip() for part in text.split(",") if part.strip()]
    unknown = [name for name in chosen if name not in DEMOS]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"unknown demo {', '.join(unknown) or text!r}; choose from {', '.join(DEMOS)}")
    return chosen


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="robot_demos", description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", type=_arms, default=list(ARMS), metavar="A,B",
                        help="arms: baxter_right, baxter_left, panda, ur5 (default all)")
    parser.add_argument("--demos", type=_demos, default=list(DEMOS), metavar="D,E", help=f"demos (default {','.join(DEMOS)})")
    parser.add_argument("--data", type=Path, default=SHARED, metavar="DIR",
                        help=f"folder of the recordings for --data (default {SHARED}; absent: shipped data only)")
    parser.add_argument("--fast", action="store_true", help="the demos' --fast (quick fits, one K, no refinement)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"JSON file (default {DEFAULT_OUT.relative_to(ROOT)})")
    args = parser.parse_args(argv)
    if not args.out.parent.is_dir():
        parser.error(f"--out {args.out}: the folder {args.out.parent} does not exist")
    if not shared_recordings(args.data):
        print(f"note: {args.data} has no recordings (*.npy): the shipped data only", file=sys.stderr)
    matrix = cases(args.data, args.arms, args.demos)
    document: dict[str, Any] = {
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "commit": _commit(),
        "command": "python benchmarks/robot_demos.py" + (" --fast" if args.fast else ""),
        "fast": bool(args.fast),
        "tolerances": {"position_m": POSITION_TOL, "orientation_rad": ORIENTATION_TOL},
        "data": str(args.data),
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "load_average_1_5_15_min_before": list(os.getloadavg()),
                    "busiest_processes_before": busiest_processes()},  # fmt: skip
        "complete": False,
        "cases": [],
    }
    try:
        for i, case in enumerate(matrix, start=1):
            record = run_case(case, args.fast)
            document["cases"].append(record)
            write_json_atomic(document, args.out)
            print(f"[{i}/{len(matrix)}] {case.arm} {case.demo} {case.data_name}: {record['verdict']} ({record['wall_s']:.0f} s)",
                  file=sys.stderr)  # fmt: skip
    except KeyboardInterrupt:
        print(f"stopped: {len(document['cases'])} of {len(matrix)} cases in {args.out}", file=sys.stderr)
        return 130
    document["complete"] = True
    document["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    document["machine"]["load_average_1_5_15_min_after"] = list(os.getloadavg())
    write_json_atomic(document, args.out)
    records = document["cases"]
    print(table(records))
    counts = {name: sum(r["verdict"] == name for r in records) for name in ("OK", "explained", "FAILED")}
    print(f"\n{len(records)} cases: {counts['OK']} OK, {counts['explained']} explained by the placement, {counts['FAILED']} failed")
    return 0 if counts["FAILED"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
