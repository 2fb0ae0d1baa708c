"""The LASA benchmark runner, its shared evaluation and its figures."""

import dataclasses
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import cdsp.learn
from cdsp.bench import lasa
from cdsp.bench.evaluation import evaluate_primitive
from cdsp.bench.figures import (
    MotionPanel,
    bounding_box,
    plot_metric_bars,
    plot_motion_grid,
    sample_field,
)
from cdsp.bench.journal import without_timing
from cdsp.bench.lasa import (
    format_table,
    run_lasa_benchmark,
    run_task,
    split_demos,
    summarize,
)
from cdsp.cli import main
from cdsp.data.demonstration import Demonstration
from cdsp.datasets.lasa import load_lasa
from cdsp.exceptions import CertificateError


@dataclasses.dataclass
class _Path:
    x: np.ndarray


class LinearPrimitive:
    """xdot = -c (x - goal): a stand-in primitive whose Euler rollouts are known exactly."""

    def __init__(self, c=2.0, goal=(0.0, 0.0), diverge_after=None):
        self.c = c
        self.goal = np.asarray(goal, dtype=float)
        self.diverge_after = diverge_after

    def velocity(self, x):
        return -self.c * (np.asarray(x, dtype=float) - self.goal)

    def rollout(self, x0, dt, n_steps):
        x = [np.asarray(x0, dtype=float)]
        for i in range(n_steps):
            if self.diverge_after is not None and i >= self.diverge_after:
                x.append(x[-1] * 10.0)  # runs away
            else:
                x.append(x[-1] + dt * self.velocity(x[-1]))
        return _Path(np.array(x))


def euler_demo(c=2.0, x0=(100.0, -50.0), n=200, dt=0.01):
    """A demonstration that is exactly the Euler rollout of LinearPrimitive(c)."""
    primitive = LinearPrimitive(c)
    x = primitive.rollout(x0, dt, n - 1).x
    return Demonstration(t=dt * np.arange(n), x=x, xdot=primitive.velocity(x), goal=np.zeros(2))


# --------------------------------------------------------------------- evaluation


def test_exact_primitive_scores_zero():
    """A primitive that reproduces its demonstrations exactly has SEA, DTWD and vRMSE 0."""
    demos = [euler_demo(x0=(100.0, -50.0)), euler_demo(x0=(-30.0, 80.0))]
    evaluation = evaluate_primitive(LinearPrimitive(), demos)
    assert evaluation.sea == 0.0
    assert evaluation.dtwd == 0.0
    assert evaluation.vrmse == 0.0
    assert [r.shape for r in evaluation.reproductions] == [(200, 2), (200, 2)]
    assert evaluation.sea_per_demo.shape == (2,)


def test_convergence_uses_five_times_the_length():
    """Convergence is judged after 5 (n - 1) Euler steps, against 0.1 units of the goal."""
    demo = euler_demo(n=200, dt=0.01)
    # |x| shrinks by (1 - c dt) per step: 111.8 * 0.98**995 ~ 2e-7 after 5x; 0.02 after 1x.
    assert evaluate_primitive(LinearPrimitive(c=2.0), [demo]).converged
    slow = evaluate_primitive(LinearPrimitive(c=0.5), [demo])  # 111.8 * 0.995**995 ~ 0.76
    assert not slow.converged
    assert slow.final_dist_max == pytest.approx(np.hypot(100, 50) * 0.995**995)


def test_diverging_primitive_is_scored_not_converged():
    """A reproduction that runs away gives infinite scores and converged False, no warning."""
    evaluation = evaluate_primitive(LinearPrimitive(diverge_after=10), [euler_demo()])
    assert not evaluation.converged
    assert evaluation.final_dist_max == np.inf
    assert evaluation.sea == np.inf


def test_evaluation_needs_test_demos():
    """An empty test set is refused."""
    with pytest.raises(ValueError, match="at least one test demonstration"):
        evaluate_primitive(LinearPrimitive(), [])


# --------------------------------------------------------------------- protocols


def test_split_protocol_all_and_holdout():
    """'all' tests on the training demos; 'holdout' trains on 0-3 and tests on 4-6."""
    demos = load_lasa("Angle")
    train, test = split_demos(demos, "all")
    assert train == demos and test == demos
    train, test = split_demos(demos, "holdout")
    assert train == demos[:4] and test == demos[4:]
    with pytest.raises(ValueError, match="expected protocol"):
        split_demos(demos, "leave-one-out")


# --------------------------------------------------------------------- runner


def test_holdout_run_on_one_shape(tmp_path):
    """Protocol holdout on one motion reports every field and writes results and figures."""
    document = run_lasa_benchmark(
        ["Line"], ["cdsp", "seds"], protocol="holdout", out_dir=tmp_path, jobs=1,
        fit_options={"n_components": 2}, progress=False,
    )  # fmt: skip
    assert json.loads((tmp_path / "results.json").read_text()) == document
    assert document["protocol"] == "holdout"
    assert document["config"]["test"] == "demos 4-6"
    for record in document["results"]:
        assert (record["n_train"], record["n_test"]) == (4, 3)
        assert len(record["sea_per_demo"]) == 3
        assert record["error"] is None
        assert record["lmi_max_eig"] < 0
        assert record["fit_s"] > 0
        assert record["n_components"] == 2
    summary = document["summary"]["cdsp"]
    assert summary["n_motions"] == 1
    assert summary["median_fit_s"] == summary["max_fit_s"] == document["results"][0]["fit_s"]
    for name in ("grid_cdsp.png", "grid_seds.png", "metrics.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"


def test_a_failed_fit_is_recorded(monkeypatch):
    """A fit that raises becomes a record with the error and converged False."""

    def refuse(*args, **kwargs):
        raise CertificateError("LMI violated", status="Maximum_Iterations_Exceeded",
                               worst_eigenvalue=0.5)  # fmt: skip

    monkeypatch.setattr(cdsp.learn, "fit", refuse)
    result = run_task("Angle", "cdsp")
    record = result.record
    assert record["error"] == "CertificateError: LMI violated"
    assert record["solver_status"] == "Maximum_Iterations_Exceeded"
    assert record["converged"] is False and record["sea"] is None
    assert result.panel.failed
    summary = summarize([record], ["cdsp"])["cdsp"]
    assert summary["n_failed"] == 1 and summary["converged_all"] is False
    assert summary["sea"] is None
    assert "1 failed" in format_table({"summary": {"cdsp": summary}})


def test_an_unexpected_task_error_does_not_stop_the_run(monkeypatch):
    """An error after the fit (a bug) is recorded as a failed task; the run completes."""

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(lasa, "evaluate_primitive", broken)
    document = run_lasa_benchmark(["Line"], ["gmr"], jobs=1, fit_options={"n_components": 2},
                                  progress=False)  # fmt: skip
    (record,) = document["results"]
    assert record["error"] == "task failed: RuntimeError: boom"
    assert document["summary"]["gmr"]["n_failed"] == 1


def test_summary_means_and_fit_times():
    """The summary averages over motions and takes median and max of the fit times."""
    records = [
        {"method": "cdsp", "sea": 1.0, "vrmse": 2.0, "dtwd": 3.0, "final_dist_max": 0.01,
         "fit_s": 1.0, "converged": True, "lmi_max_eig": -0.2, "error": None},
        {"method": "cdsp", "sea": 3.0, "vrmse": 4.0, "dtwd": 5.0, "final_dist_max": 0.03,
         "fit_s": 4.0, "converged": True, "lmi_max_eig": -0.1, "error": None},
        {"method": "cdsp", "sea": 5.0, "vrmse": 6.0, "dtwd": 7.0, "final_dist_max": 0.05,
         "fit_s": 2.0, "converged": False, "lmi_max_eig": -0.3, "error": None},
    ]  # fmt: skip
    summary = summarize(records, ["cdsp"])["cdsp"]
    assert (summary["sea"], summary["vrmse"], summary["dtwd"]) == (3.0, 4.0, 5.0)
    assert summary["final_dist_max"] == pytest.approx(0.03)
    assert (summary["median_fit_s"], summary["max_fit_s"]) == (2.0, 4.0)
    assert (summary["n_converged"], summary["n_motions"], summary["converged_all"]) == (2, 3, False)
    assert summary["lmi_max_eig_max"] == -0.1
    table = format_table({"summary": {"cdsp": summary}})
    assert "2/3" in table and "3.0" in table


def test_unknown_method_and_bad_jobs_are_refused():
    """Methods outside cdsp/cdsp-sd/seds/gmr and jobs < 1 raise ValueError before any work."""
    with pytest.raises(ValueError, match="expected methods from"):
        run_lasa_benchmark(["Angle"], ["dmp"], progress=False)
    with pytest.raises(ValueError, match="expected jobs >= 1"):
        run_lasa_benchmark(["Angle"], ["cdsp"], jobs=0, progress=False)


@pytest.mark.slow
def test_two_worker_processes_give_the_same_results(tmp_path):
    """Running tasks in 2 worker processes gives the same scores as running them in-process."""
    options = {"n_components": 2}
    serial = run_lasa_benchmark(["Angle", "Line"], ["cdsp", "gmr"], jobs=1, fit_options=options,
                                progress=False)  # fmt: skip
    parallel = run_lasa_benchmark(["Angle", "Line"], ["cdsp", "gmr"], jobs=2,
                                  fit_options=options, progress=False)  # fmt: skip
    for a, b in zip(serial["results"], parallel["results"]):
        assert (a["shape"], a["method"]) == (b["shape"], b["method"])
        assert a["sea"] == b["sea"] and a["dtwd"] == b["dtwd"]


# --------------------------------------------------------------------- figures


def test_figures_are_written(tmp_path):
    """The motion grid and the metric bars are written as PNG files, also with missing values."""
    demo = euler_demo()
    field = sample_field(LinearPrimitive(), bounding_box([demo.x]))
    assert field.u.shape == (40, 40)
    panels = [
        MotionPanel("ok", (demo.x,), (demo.x,), np.zeros(2), field=field, note="SEA 0"),
        MotionPanel("failed", (demo.x,), (), np.zeros(2), note="fit failed", failed=True),
    ]
    grid = plot_motion_grid(panels, tmp_path / "grid.png", title="test")
    bars = plot_metric_bars({"cdsp": {"sea": 1.0, "dtwd": 2.0, "vrmse": 3.0, "median_fit_s": 0.5},
                             "gmr": {"sea": None, "dtwd": 2.5}}, tmp_path / "bars.png")  # fmt: skip
    for path in (grid, bars):
        assert path.read_bytes()[:4] == b"\x89PNG"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bars.png", "grid.png"]


def test_bounding_box_adds_ten_percent_per_side():
    """The field's box is the demonstrations' box enlarged by 10 % of its size per side."""
    box = bounding_box([np.array([[0.0, 0.0], [10.0, 20.0]])])
    assert np.allclose(box, [[-1.0, 11.0], [-2.0, 22.0]])


# --------------------------------------------------------------------- state-dependent metric


_SD_FAST = {"n_components": 2, "refine_iterations": 5,
            "sd_options": {"demo_points": 40, "region_points": 32, "spare_points": 16, "pool_points": 256,
                           "check_per_axis": 40}}  # fmt: skip


def test_cdsp_sd_records_its_certificate_and_region_starts(tmp_path):
    """A cdsp-sd task records certified_margin, the region, 200 converged region starts, and the distance figure."""
    document = run_lasa_benchmark(["Line"], ["cdsp-sd"], out_dir=tmp_path, jobs=1, fit_options=_SD_FAST,
                                  progress=False)  # fmt: skip
    (record,) = document["results"]
    assert record["error"] is None
    assert record["certified_margin"] < 0 and record["lmi_max_eig"] == record["certified_margin"]
    assert record["region_starts"] == 200 and record["region_starts_converged"] == 200
    assert record["region_start_warnings"] == 0
    assert 0 <= record["starts_in_region"] <= 7 and record["demo_region_warnings"] == 7 - record["starts_in_region"]
    assert set(record["certified_box"]) == {"lower", "upper"}
    summary = document["summary"]["cdsp-sd"]
    assert summary["certified_margin_max"] == record["certified_margin"]
    assert summary["region_starts_converged"] == 200
    assert (tmp_path / "distance_cdsp-sd.png").read_bytes()[:4] == b"\x89PNG"
    assert "cdsp-sd" in format_table(document)


def test_distance_figure_is_written(tmp_path):
    """The squared-distance diagnostic draws one panel per motion to a PNG."""
    from cdsp.bench.figures import DistancePanel, plot_distance_grid

    t = np.linspace(0.0, 1.0, 50)
    panel = DistancePanel("m", (t,), (np.exp(-t) + t * (1 - t),), (np.exp(-2 * t),))
    path = plot_distance_grid([panel, panel], tmp_path / "d.png", title="test")
    assert path.read_bytes()[:4] == b"\x89PNG"


# --------------------------------------------------------------------- interruption, resume, load


_SHAPES = "Angle,Sshape,CShape,GShape"
_FAST_CLI = ["--methods", "cdsp", "--components", "2", "--protocol", "holdout", "--no-figures"]


def _bench_lasa(out, *extra):
    return ["bench", "lasa", "--shapes", _SHAPES, *_FAST_CLI, "--out", str(out), *extra]


def _wait_for(predicate, process, timeout=600.0):
    started = time.perf_counter()
    while not predicate():
        assert process.poll() is None, f"the run ended first: {process.communicate()[1][-2000:]}"
        assert time.perf_counter() - started < timeout, "nothing appeared"
        time.sleep(0.05)


def _results(folder):
    return json.loads((folder / "results.json").read_text())


def test_an_interrupted_run_resumes_to_the_results_of_an_uninterrupted_one(tmp_path, capsys):
    """SIGINT after the first finished task: exit 130 at once, the task kept; --resume completes the same results."""
    reference, run = tmp_path / "reference", tmp_path / "run"
    assert main(_bench_lasa(reference, "--jobs", "1", "-q")) == 0

    process = subprocess.Popen([sys.executable, "-m", "cdsp.cli", *_bench_lasa(run, "--jobs", "2")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    finished = lambda: [p for p in (run / "tasks").glob("*.json") if p.name != "run.json"]  # noqa: E731
    _wait_for(lambda: run.is_dir() and finished(), process)
    process.send_signal(signal.SIGINT)
    sent = time.perf_counter()
    _, stderr = process.communicate(timeout=120)
    stopped_after = time.perf_counter() - sent
    assert process.returncode == 130, stderr[-2000:]
    assert stopped_after < 15.0, f"stopped {stopped_after:.1f} s after SIGINT"  # about 1 s; a loose bound
    assert "--resume" in stderr and "Traceback" not in stderr
    kept = sorted(p.stem for p in finished())
    partial = _results(run)
    assert partial["complete"] is False and len(kept) < 4
    assert sorted(f"{r['shape']}.{r['method']}" for r in partial["results"]) == kept
    assert sorted(partial["missing"] + kept) == sorted(f"{s}.cdsp" for s in _SHAPES.split(","))

    capsys.readouterr()
    assert main(_bench_lasa(run, "--jobs", "1", "--resume")) == 0
    assert f"{len(kept)} of 4 task(s) reused" in capsys.readouterr().err
    resumed, whole = _results(run), _results(reference)
    assert resumed["complete"] is True
    assert without_timing(resumed) == without_timing(whole)
    for record in resumed["results"]:  # a reused task keeps the timing it was measured with
        if f"{record['shape']}.cdsp" in kept:
            assert record["fit_s"] == next(r for r in partial["results"] if r["shape"] == record["shape"])["fit_s"]


def test_resume_with_another_configuration_is_refused_and_a_new_run_sets_the_old_aside(tmp_path, capsys):
    """--resume of another configuration exits 2 naming it; a new run moves the old results out at once."""
    out = tmp_path / "run"
    assert main(["bench", "lasa", "--shapes", "Line", "--methods", "gmr", "--components", "2", "--no-figures",
                 "-q", "--jobs", "1", "--out", str(out)]) == 0  # fmt: skip
    old = _results(out)
    capsys.readouterr()
    assert main(["bench", "lasa", "--shapes", "Line", "--methods", "seds", "--components", "2", "--no-figures",
                 "-q", "--jobs", "1", "--out", str(out), "--resume"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "methods: ['gmr'] there, ['seds'] now" in err and "Traceback" not in err
    assert _results(out) == old  # refused before touching anything

    # a new run of another configuration, stopped by SIGTERM as soon as it has started
    process = subprocess.Popen([sys.executable, "-m", "cdsp.cli", "bench", "lasa", "--shapes", "Sine", "--methods", "seds",
                                "--no-figures", "--jobs", "1", "--out", str(out)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    _wait_for(lambda: (out / "results.json").is_file() and _results(out)["config"]["shapes"] == ["Sine"], process)
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 143, stderr[-2000:]
    current = _results(out)
    assert current["complete"] is False and current["missing"] == ["Sine.seds"]
    assert _results(out / "previous") == old
    assert sorted(p.name for p in (out / "tasks").iterdir()) == ["run.json"]


def test_results_do_not_depend_on_the_machines_load(busy_cores):
    """The same run on an idle and on a busy machine gives the same results.json, timing fields aside.

    cdsp-sd with its default options: its convex scheme once stopped at a wall-clock budget,
    so a busy machine got another model (49 iterations instead of 44 on this motion).
    """
    options = {"seed": 0, "n_components": 2}
    idle = run_lasa_benchmark(["Line"], ["cdsp-sd"], jobs=1, fit_options=options, progress=False)
    with busy_cores():
        busy = run_lasa_benchmark(["Line"], ["cdsp-sd"], jobs=1, fit_options=options, progress=False)
    assert idle["results"][0]["error"] is None
    assert without_timing(busy) == without_timing(idle)


def test_a_run_with_gmr_and_certified_methods_draws_the_comparison_figures(tmp_path):
    """The best certified method's reproductions beside GMR's, and the SEA per motion with the anchors."""
    document = run_lasa_benchmark(["Line"], ["cdsp", "cdsp-warp", "gmr"], protocol="all", out_dir=tmp_path, jobs=1,
                                  fit_options={"n_components": 2}, progress=False)  # fmt: skip
    warp = next(r for r in document["results"] if r["method"] == "cdsp-warp")
    assert warp["error"] is None and warp["converged"] and warp["lmi_max_eig"] < 0
    assert warp["info"]["selected"] in ("plain", "warped")
    for name in ("grid_best_certified_vs_gmr.png", "sea_per_motion.png", "grid_cdsp-warp.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"


def test_the_sea_chart_names_every_method_and_anchor(tmp_path, monkeypatch):
    from cdsp.bench import figures
    from cdsp.bench.anchors import LASA_ALL_ANCHORS

    kept = []
    save = figures._save
    monkeypatch.setattr(figures, "_save", lambda fig, path: kept.append(fig) or save(fig, path))
    sea = {"cdsp": {"Angle": 140.0, "CShape": 245.0}, "gmr": {"Angle": 130.0, "CShape": None}}
    sea.update({name: {s: scores.get(s) for s in ("Angle", "CShape")} for name, scores in LASA_ALL_ANCHORS.items()})
    figures.plot_sea_per_motion(sea, tmp_path / "sea.png", title="test")
    (fig,) = kept
    (ax,) = fig.axes
    assert "[mm²]" in ax.get_ylabel() and ax.get_xlabel() == "motion"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["cdsp", "gmr", "LPV-DS", "Euclideanizing Flows"]
    assert len(ax.patches) == 2 + 1 + 2 + 2  # no bar for a missing value
