"""The orientation benchmark on a couple of motions, and the Cartesian DMP peer."""

import json

import numpy as np
import pytest

from cdsp.bench.dmp import fit_dmp, run_dmp
from cdsp.bench.journal import without_timing
from cdsp.bench.orientation import (
    format_table,
    mean_demonstration,
    perturbed_starts,
    run_orientation_benchmark,
)
from cdsp.datasets.synthetic_orientation import synthetic_orientation_motions
from cdsp.spaces import quaternion as quat


def test_mean_demonstration_ends_at_the_goal_and_lies_among_the_demos():
    motion = synthetic_orientation_motions()[0]
    t, q = mean_demonstration(list(motion.demos), motion.goal)
    assert quat.distance(q[-1], motion.goal) < 1e-12
    spread = max(quat.distance(d.quaternion[0], q[0]) for d in motion.demos)
    assert spread < 0.5


def test_perturbed_starts_are_turned_by_the_stated_angles():
    start = quat.from_rotation_vector([0.3, 0.0, 0.0])
    starts = perturbed_starts(start, 50, np.random.default_rng(0))
    angles = quat.distance(starts, start[None, :])
    assert np.all((angles > 0.2 - 1e-9) & (angles < 0.5 + 1e-9))


def test_dmp_imitates_a_trajectory_and_reaches_a_new_goal():
    motion = synthetic_orientation_motions()[1]
    demo = motion.demos[0]
    dmp, _ = fit_dmp(demo.t, demo.position, demo.quaternion)
    _, q = run_dmp(dmp, np.zeros(3), demo.start_quaternion, np.zeros(3), demo.goal_quaternion, demo.n_samples)
    assert np.mean(quat.distance(q, demo.quaternion)) < 0.05
    goal = quat.multiply(quat.from_rotation_vector([0, 0, 0.3]), demo.goal_quaternion)
    _, q = run_dmp(dmp, np.zeros(3), demo.start_quaternion, np.zeros(3), goal, 4 * demo.n_samples)
    assert quat.distance(q[-1], goal) < 1e-3


def test_benchmark_writes_results_and_figures(tmp_path):
    document = run_orientation_benchmark(motions=[0], out_dir=tmp_path, jobs=1, progress=False,
                                         fit_options={"n_components": 3})  # fmt: skip
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["summary"] == document["summary"]
    assert {r["method"] for r in saved["results"]} == {"cdsp", "cdsp-uncoupled", "cdsp-untimed", "dmp"}
    for record in saved["results"]:
        assert record["unit_norm_err_max"] < 1e-12
        assert record["demo_final_max"] < 1e-3
        # the path after time warping can only be closer than the time-aligned samples
        assert 0.0 < record["demo_path_err"] <= record["demo_err"]
        assert 0.0 < record["perturbed_path_err"] <= record["perturbed_err"]
    by_method = {r["method"]: r for r in saved["results"]}
    assert {by_method[m]["random_converged"] for m in ("cdsp", "cdsp-uncoupled", "cdsp-untimed")} == {100}
    # the same field: the time law changes the timing, hardly the path
    assert by_method["cdsp"]["demo_err"] < by_method["cdsp-untimed"]["demo_err"]
    assert by_method["cdsp"]["demo_path_err"] == pytest.approx(by_method["cdsp-untimed"]["demo_path_err"], abs=0.02)
    # the coupling does not pull from the demonstrations' starts, and brings perturbed starts closer
    assert by_method["cdsp"]["demo_err"] == pytest.approx(by_method["cdsp-uncoupled"]["demo_err"], abs=1e-9)
    assert by_method["cdsp"]["perturbed_err"] < 0.5 * by_method["cdsp-uncoupled"]["perturbed_err"]
    assert all(r["perturbed_peak_speed"] > 0 for r in saved["results"])
    assert 0.8 < by_method["dmp"]["perturbed_peak_speed"] < 1.2  # a DMP keeps its demonstration's pace
    assert (tmp_path / "quaternions.png").stat().st_size > 10_000
    assert (tmp_path / "errors.png").stat().st_size > 5_000
    assert "cdsp/dmp" in format_table(document["summary"])
    for key in ("ratios_cdsp_over_dmp", "ratios_cdsp_uncoupled_over_dmp", "ratios_cdsp_untimed_over_dmp"):
        assert set(document["summary"][key]) >= {"demo_path_err", "perturbed_path_err"}


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match="methods"):
        run_orientation_benchmark(motions=[0], methods=["lpvds"], progress=False)
    with pytest.raises(ValueError, match="0..49"):
        run_orientation_benchmark(motions=[50], progress=False)


@pytest.mark.slow
def test_results_do_not_depend_on_the_machines_load(busy_cores):
    """One motion on an idle and on a busy machine: the same results, timing fields aside."""
    options = {"n_components": 3}
    idle = run_orientation_benchmark(motions=[0], methods=["cdsp"], jobs=1, progress=False, fit_options=options)
    with busy_cores():
        busy = run_orientation_benchmark(motions=[0], methods=["cdsp"], jobs=1, progress=False, fit_options=options)
    assert without_timing(busy) == without_timing(idle)
