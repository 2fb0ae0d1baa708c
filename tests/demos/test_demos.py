"""Every demo runs headless with fast settings: three converged runs, limits kept, HTML < 20 MB."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
POURING = ROOT.parent / "shared" / "data" / "robottasks" / "pouring.npy"
MAX_HTML_BYTES = 20 * 1024 * 1024


def _check_summary(out: str) -> None:
    assert ": OK" in out, out
    for run in ("playback", "push", "goal_change"):
        line = next(l for l in out.splitlines() if l.strip().startswith(run))
        millimetres, radians = (float(v) for v in re.search(r"final error\s+([\d.]+) mm\s+([\d.]+) rad", line).groups())
        assert "converged" in line and "limits kept" in line, line
        assert millimetres < 5.0 and radians < 0.02, line
    assert "push, gripper moved 0.1" in out  # the 10 cm push happened


@pytest.mark.parametrize("name", ["draw", "pour", "pick_and_place", "insert_wire"])
def test_demo_runs_headless(name, tmp_path, capsys):
    """main(argv) exits 0, prints a summary of three converged runs and writes a small HTML file."""
    module = importlib.import_module(f"robots.demos.{name}")
    assert module.main(["--fast", "--out", str(tmp_path)]) == 0
    _check_summary(capsys.readouterr().out)
    (html,) = tmp_path.glob("*.html")
    assert 500_000 < html.stat().st_size < MAX_HTML_BYTES


def test_demo_script_runs_from_the_command_line(tmp_path):
    """``python demos/draw.py --fast --no-html`` works as a plain script (exit 0)."""
    completed = subprocess.run(
        [sys.executable, str(ROOT / "demos" / "draw.py"), "--fast", "--no-html", "--shape", "Angle"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert completed.returncode == 0, completed.stdout + completed.stderr
    assert "draw Angle" in completed.stdout


def test_bad_option_is_a_usage_error(capsys):
    """An out-of-range --size exits 2 with a one-line message."""
    from robots.demos import draw

    assert draw.main(["--size", "5", "--no-html"]) == 2
    assert "--size must be within" in capsys.readouterr().err


@pytest.mark.slow
def test_pour_learns_from_the_real_recording(tmp_path, capsys):
    """``--data ../shared/data/robottasks/pouring.npy``: the real poses, placed in Baxter's workspace."""
    if not POURING.exists():
        pytest.skip(f"{POURING} is not here (the shared data folder is absent)")
    from robots.demos import pour

    assert pour.main(["--fast", "--data", str(POURING), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "9 demonstrations" in out
    assert ": OK" in out
