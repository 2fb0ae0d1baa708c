"""Every benchmark figure has a title, axis labels with units and a legend; every summary table's
headers carry units; a finished run's figures can be redrawn from what it stored."""

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from cdsp.bench import figures, intent, lasa, orientation, pose_figures, robottasks
from cdsp.bench.figures import DistancePanel, FieldSamples, MotionPanel, redraw_figures
from cdsp.exceptions import ParameterError

_UNIT = re.compile(r"\[[^\]]+\]")


@pytest.fixture
def drawn(monkeypatch):
    """The matplotlib figures the plotting functions save (drawn as usual, then kept here)."""
    kept = []
    save = figures._save

    def keep(fig, path):
        kept.append(fig)
        return save(fig, path)

    monkeypatch.setattr(figures, "_save", keep)
    monkeypatch.setattr(pose_figures, "_save", keep)
    return kept


def _visible_axes(fig):
    return [ax for ax in fig.axes if ax.axison]


def _check_labelled(fig):
    """Axis labels with a unit in brackets on every visible panel, a title, and a legend."""
    axes = _visible_axes(fig)
    assert axes
    for ax in axes:  # a shared x axis is labelled once, under its column
        xlabels = [sibling.get_xlabel() for sibling in ax.get_shared_x_axes().get_siblings(ax)]
        assert any(_UNIT.search(x) or x in ("method", "task") for x in xlabels), xlabels
        assert _UNIT.search(ax.get_ylabel()), ax.get_ylabel()
    assert fig._suptitle is not None and fig._suptitle.get_text().strip()


def _legend_texts(fig):
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None]
    return [text.get_text() for legend in legends for text in legend.get_texts()]


def _line(n=20):
    t = np.linspace(0.0, 1.0, n)
    return np.column_stack([10 * t, 5 * t**2])


def test_motion_grid_labels_positions_in_mm_and_has_one_legend(drawn, tmp_path):
    demo = _line()
    field = FieldSamples(np.linspace(0, 10, 5), np.linspace(0, 5, 5), np.ones((5, 5)), np.zeros((5, 5)))
    panels = [MotionPanel("a", (demo,), (demo + 0.1,), np.zeros(2), field=field, note="SEA 1 mm²"),
              MotionPanel("b", (demo,), (), np.zeros(2), note="fit failed", failed=True)]  # fmt: skip
    figures.plot_motion_grid(panels, tmp_path / "grid.png", title="LASA test")
    (fig,) = drawn
    _check_labelled(fig)
    for ax in _visible_axes(fig):
        assert (ax.get_xlabel(), ax.get_ylabel()) == ("x [mm]", "y [mm]")
    assert {"demonstrations", "reproductions", "goal"} <= set(_legend_texts(fig))


def test_metric_bars_and_distance_grid_carry_units(drawn, tmp_path):
    summary = {"cdsp": {"sea": 1.0, "dtwd": 2.0, "vrmse": 3.0, "median_fit_s": 0.5}, "gmr": {"sea": None}}
    figures.plot_metric_bars(summary, tmp_path / "bars.png")
    t = np.linspace(0.0, 1.0, 30)
    panel = DistancePanel("m", (t,), (np.exp(-t),), (np.exp(-2 * t),))
    figures.plot_distance_grid([panel], tmp_path / "d.png", title="test")
    bars, distance = drawn
    _check_labelled(bars)
    assert [ax.get_ylabel() for ax in bars.axes] == ["mean SEA [mm²]", "mean DTWD [mm]", "mean vRMSE [mm/s]",
                                                     "median fit time [s]"]  # fmt: skip
    _check_labelled(distance)
    assert len(_legend_texts(distance)) == 3


def _quaternion_data():
    t = np.linspace(0.0, 1.0, 10)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (10, 1))
    return {(0, m): {"t": t, "q": q, "demos": [(t, q)]} for m in orientation.METHODS}


def test_quaternion_panels_give_every_method_its_own_style_and_a_legend(drawn, tmp_path):
    pose_figures.plot_quaternion_panels(_quaternion_data(), tmp_path / "q.png")
    (fig,) = drawn
    _check_labelled(fig)
    ax = fig.axes[0]
    styles = [(line.get_color(), line.get_linestyle()) for line in ax.get_lines()[1:]]  # after the demonstration
    assert len(styles) == len(orientation.METHODS) and len(set(styles)) == len(styles)
    assert set(orientation.METHODS) <= set(_legend_texts(fig))


def _pose_records():
    return [{"task": t, "protocol": p, "method": m, "sea": 10.0 + i, "ori_err": 0.1 + 0.01 * i}
            for i, (t, p, m) in enumerate((t, p, m) for t in ("openbox", "pouring") for p in ("all", "holdout")
                                          for m in ("cdsp", "dmp"))]  # fmt: skip


def test_robottasks_errors_keep_the_protocols_apart_with_their_own_units(drawn, tmp_path):
    robottasks.write_figures({"results": _pose_records()}, tmp_path)
    (fig,) = drawn
    _check_labelled(fig)
    axes = _visible_axes(fig)
    assert len(axes) == 4  # 2 protocols x 2 quantities
    assert [ax.get_ylabel() for ax in axes] == ["position SEA [cm²]", "orientation error [rad]"] * 2
    titles = [ax.get_title() for ax in axes]
    assert all("protocol all" in title for title in titles[:2]) and all("protocol holdout" in t for t in titles[2:])
    assert {"cdsp", "dmp"} <= set(_legend_texts(fig))
    # every bar is one record's value: the all-protocol panel shows no holdout number
    heights = sorted(round(bar.get_height(), 6) for bar in axes[0].patches)
    assert heights == sorted(r["sea"] for r in _pose_records() if r["protocol"] == "all")


def test_orientation_error_boxes_are_labelled_in_rad(drawn, tmp_path):
    records = [{"method": m, **{key: 0.1 + i for key in orientation.ERROR_PANELS}}
               for i, m in enumerate(orientation.METHODS)]  # fmt: skip
    pose_figures.plot_error_distributions(records, tuple(orientation.ERROR_PANELS), tmp_path / "e.png",
                                          labels=orientation.ERROR_PANELS, ylabel="mean angle error", title="t")  # fmt: skip
    (fig,) = drawn
    _check_labelled(fig)
    assert all(ax.get_ylabel() == "mean angle error [rad]" for ax in fig.axes)


def test_intent_accuracy_has_distinct_styles_and_one_legend_for_both_panels(drawn, tmp_path):
    percent = [0, 50, 100]
    exp1 = {m: {"accuracy_vs_observed": [0.2, 0.5, 1.0]} for m in intent._methods("exp1")}
    exp2 = {m: {"accuracy_vs_observed": [0.3, 0.6, 0.9]} for m in intent._methods("exp2")}
    document = {"config": {"percent_observed": percent, "seeds": [0, 1]}, "results": {"exp1": exp1, "exp2": exp2}}
    intent.plot_accuracy(document, tmp_path / "a.png")
    (fig,) = drawn
    _check_labelled(fig)
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    drawn_methods = [m for m in intent.FIGURE_METHODS if m in exp2]  # the figure's selection; results.json has all
    assert len(_legend_texts(fig)) == len(drawn_methods)
    styles = [(line.get_color(), line.get_linestyle(), line.get_marker()) for line in fig.axes[1].get_lines()]
    assert len(styles) == len(drawn_methods) and len({s[0] for s in styles}) == len(styles)


# --------------------------------------------------------------------- tables


def test_lasa_table_headers_carry_units_and_columns_align():
    entry = {"sea": 140.0, "vrmse": 5.34, "dtwd": 171.2, "median_fit_s": 2.13, "max_fit_s": 3.06,
             "n_converged": 2, "n_motions": 2, "n_failed": 0}  # fmt: skip
    header, rule, row = lasa.format_table({"summary": {"cdsp": entry}}).splitlines()
    for label in ("mean SEA [mm^2]", "mean vRMSE [mm/s]", "mean DTWD [mm]", "median fit [s]", "max fit [s]"):
        assert label in header
    assert len(header) == len(rule) == len(row)
    for label, value in (("mean SEA [mm^2]", "140.0"), ("max fit [s]", "3.06")):  # right-aligned under it
        assert row.index(value) + len(value) == header.index(label) + len(label)


def test_pose_and_intent_table_headers_carry_units():
    summary = {m: {"demo_err_mean": 0.05, "demo_path_err_mean": 0.03, "perturbed_err_mean": 0.07,
                   "perturbed_path_err_mean": 0.04, "perturbed_peak_speed_median": 1.3, "demo_final_max": 1e-4,
                   "perturbed_final_max": 1e-4, "unit_norm_err_max": 2e-16, "fit_s_median": 1.2, "converged": 2,
                   "n_motions": 2} for m in ("cdsp", "dmp")}  # fmt: skip
    lines = orientation.format_table(summary).splitlines()
    assert all(label in lines[1] for label in ("demo err [rad]", "perturbed err [rad]", "final max [rad]",
                                                "median fit [s]"))  # fmt: skip
    assert lines[2].index("1.00e-04") + len("1.00e-04") == lines[1].index("final max [rad]") + len("final max [rad]")
    header = robottasks.format_table([]).splitlines()[0]
    for label in ("pos SEA [cm^2]", "pos DTWD [cm]", "ori err [rad]", "pos final max [cm]", "fit [s]"):
        assert label in header
    spread = {"mean": 2.0, "sd": 0.5, "per_seed": [1.5, 2.5]}
    block = {"n": 3, "sc1": spread, "sc2": spread, "mean_inference_time_s": spread, "median_frame_ms": 2.5}
    table = intent.format_table({"results": {"exp1": {"gmm": block}, "exp2": {}, "gradem_exp1_subset": {"gradem": block}}})
    header, _, row, gradem = table.splitlines()
    assert "2.0 +- 0.5" in row
    assert "t_inf [s]" in header and "frame [ms]" in header and "SC1 [reaches]" in header
    assert len(row) == len(header) == len(gradem) and gradem.startswith("gradem_exp1_subset")


# --------------------------------------------------------------------- redrawing


def test_a_finished_run_is_redrawn_from_its_files_without_changing_them(tmp_path):
    run = tmp_path / "run"
    lasa.run_lasa_benchmark(["Line"], ["gmr"], out_dir=run, jobs=1, fit_options={"n_components": 2},
                            progress=False)  # fmt: skip
    stored = {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file() and p.suffix != ".png"}
    written = redraw_figures(run, tmp_path / "again")
    assert sorted(p.name for p in written) == ["grid_gmr.png", "metrics.png", "sea_per_motion.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in written)
    assert stored == {p.relative_to(run): p.read_bytes() for p in run.rglob("*") if p.is_file() and p.suffix != ".png"}

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
    try:
        import redraw_figures as script
    finally:
        sys.path.pop(0)
    assert script.main(["--all", str(tmp_path), "--out", str(tmp_path / "script")]) == 0
    assert (tmp_path / "script" / "run" / "grid_gmr.png").is_file()

    document = json.loads((run / "results.json").read_text())
    (run / "results.json").write_text(json.dumps({**document, "complete": False}))
    with pytest.raises(ParameterError, match="not complete"):
        redraw_figures(run, tmp_path / "never")
    with pytest.raises(ParameterError, match="no finished benchmark run"):
        redraw_figures(tmp_path / "nothing")
