"""The learning core works alone; what needs an extra says which one to install, in one line."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from cdsp import metrics
from cdsp._extras import EXTRAS, require, require_extra
from cdsp.exceptions import CdspError, MissingExtraError
from cdsp.recordings import read_bag

#: Every module an extra installs: blocked together, they leave the learning core alone.
ALL_EXTRAS = tuple(module for modules in EXTRAS.values() for module in modules)


def _cdsp_without(modules, *argv, cwd=None):
    """Run ``cdsp ARGV`` in a fresh interpreter in which ``modules`` cannot be imported."""
    script = textwrap.dedent(f"""
        import sys
        for name in {list(modules)!r}:
            sys.modules[name] = None  # an import of it fails as if it were not installed
        from cdsp.cli import main
        sys.exit(main({list(argv)!r}))
    """)
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=cwd, timeout=300)


def _one_line_naming(result, command, extra):
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith(f"cdsp {command}: error: ")
    assert f"pip install 'cdsp[{extra}]'" in lines[0]


def test_demo_without_pinocchio_names_the_robots_extra(tmp_path):
    """`cdsp demo draw` without Pinocchio: exit 2, one line naming the robots extra, nothing written."""
    result = _cdsp_without(["pinocchio"], "demo", "draw", "--out", str(tmp_path / "demo"))
    _one_line_naming(result, "demo", "robots")
    assert "pinocchio" in result.stderr
    assert not (tmp_path / "demo").exists()


def test_play_without_meshcat_names_the_robots_extra(tmp_path):
    """`cdsp play` without meshcat says to install the robots extra."""
    model = tmp_path / "line.json"
    assert _cdsp_without([], "fit", "--lasa", "Line", "--method", "gmr", "--components", "2", "-o", str(model)).returncode == 0
    result = _cdsp_without(["meshcat"], "play", str(model), "--html", str(tmp_path / "play.html"))
    _one_line_naming(result, "play", "robots")
    assert "meshcat" in result.stderr


def test_bench_without_tqdm_names_the_bench_extra(tmp_path):
    """`cdsp bench lasa` without the bench extra's packages stops before any work."""
    result = _cdsp_without(["tqdm", "movement_primitives"], "bench", "lasa", "--shapes", "Line", "--out", str(tmp_path / "b"))
    _one_line_naming(result, "bench", "bench")
    assert "tqdm" in result.stderr and "movement_primitives" in result.stderr
    assert not (tmp_path / "b").exists()


def test_fit_rollout_info_need_no_extra(tmp_path):
    """With every extra's modules blocked, the learning core fits, rolls out and describes a model."""
    model = tmp_path / "angle.json"
    fit = _cdsp_without(ALL_EXTRAS, "fit", "--lasa", "Angle", "--components", "2", "-o", str(model))
    assert fit.returncode == 0, fit.stderr
    rollout = _cdsp_without(ALL_EXTRAS, "rollout", str(model), "--start=-180,10", "-o", str(tmp_path / "path.csv"))
    assert rollout.returncode == 0, rollout.stderr
    assert (tmp_path / "path.csv").read_text().startswith("t,x1,x2")
    info = _cdsp_without(ALL_EXTRAS, "info", str(model))
    assert info.returncode == 0 and "contraction certificate holds" in info.stdout, info.stderr


def test_dtw_without_dtw_python_names_the_bench_extra(monkeypatch):
    """DTW scores are imported when computed: without dtw-python they name the bench extra."""
    monkeypatch.setitem(sys.modules, "dtw", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'cdsp\[bench\]'") as error:
        metrics.dtw_distance(np.zeros((5, 2)), np.ones((5, 2)))
    assert (error.value.extra, error.value.modules) == ("bench", ("dtw",))
    assert metrics.velocity_rmse(np.zeros((5, 2)), np.ones((5, 2))) == pytest.approx(np.sqrt(2))  # the others need none


def test_bag_without_rosbags_names_the_recordings_extra(monkeypatch, tmp_path):
    """Reading a ROS bag without rosbags names the recordings extra."""
    monkeypatch.setitem(sys.modules, "rosbags.highlevel", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'cdsp\[recordings\]'"):
        read_bag(tmp_path / "reach.bag")


def test_missing_extra_error_is_a_cdsp_error_and_an_import_error(monkeypatch):
    """`except CdspError` and `except ImportError` both catch it; require_extra imports nothing."""
    monkeypatch.setitem(sys.modules, "toppra", None)
    with pytest.raises(MissingExtraError) as error:
        require_extra("robots", "retiming")
    assert isinstance(error.value, CdspError) and isinstance(error.value, ImportError)
    assert error.value.modules == ("toppra",)
    assert require("numpy", "bench", "numbers") is np


def test_executor_ray_without_ray_names_the_ray_extra(tmp_path):
    """`--executor ray` without Ray: exit 2, one line naming the ray extra, before any fit."""
    result = _cdsp_without(["ray"], "library", "fit", "--lasa", "Line", "--out", str(tmp_path / "lib"), "--executor", "ray")
    _one_line_naming(result, "library", "ray")
    assert not (tmp_path / "lib").exists()
    result = _cdsp_without(["ray"], "bench", "lasa", "--shapes", "Line", "--out", str(tmp_path / "b"), "--executor", "ray")
    _one_line_naming(result, "bench", "ray")
    assert not (tmp_path / "b").exists()


def test_library_without_the_bench_extra_names_it(tmp_path):
    result = _cdsp_without(["tqdm"], "library", "fit", "--lasa", "Line", "--out", str(tmp_path / "lib"))
    _one_line_naming(result, "library", "bench")
    assert not (tmp_path / "lib").exists()
