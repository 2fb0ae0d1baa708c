"""``cdsp play`` exit codes: 0 every run converged within the limits, 1 a run failed, 2 bad input."""

from __future__ import annotations

import numpy as np
import pytest

import cdsp
from cdsp import Demonstration
from cdsp.cli import main

#: Goal of the reaches [m], in front of Baxter's right gripper; play starts 0.1 m off it (-y, +z).
GOAL = np.array([0.74, -0.12, -0.06])


def reach_demonstrations():
    """Three 1.5 s reaches in metres ending at GOAL, the first from play's default start."""
    t = np.linspace(0.0, 1.5, 76)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 1.5)
    demos = []
    for i, offset in enumerate([(0.0, -0.1, 0.1), (0.03, -0.12, 0.08), (-0.03, -0.08, 0.12)]):
        start = GOAL + np.array(offset)
        x = start + s[:, None] * (GOAL - start) + np.sin(np.pi * s)[:, None] * [0.02, 0.0, 0.0]
        demos.append(Demonstration.from_positions(t, x, goal=GOAL, label=f"reach[{i}]"))
    return demos


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A constant-metric and a cdsp-sd 3-D position model in metres, saved."""
    folder = tmp_path_factory.mktemp("play")
    demos = reach_demonstrations()
    plain = cdsp.save(cdsp.fit(demos, n_components=2), folder / "reach.json")
    sd_model = cdsp.fit(demos, method="cdsp-sd", n_components=2, refine_samples=100, refine_iterations=15,
                        sd_options={"check_per_axis": 20, "pool_points": 2048})  # fmt: skip
    assert sd_model.in_certified_region(GOAL + [0.0, -0.1, 0.1])  # play's default start is certified
    return {"plain": plain, "sd": cdsp.save(sd_model, folder / "reach_sd.json")}


def play(capsys, *argv):
    code = main(["play", *[str(arg) for arg in argv]])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_every_run_converged_exits_0(models, capsys):
    """Plain, pushed and goal-changed runs all converge: exit 0, OK, no warning."""
    code, out, err = play(capsys, models["plain"])
    assert code == 0, out + err
    assert ": OK" in out and "warning" not in err


@pytest.mark.parametrize(
    "goal_shift",
    [pytest.param("2,0,0", id="goal-2m-away"), pytest.param("-0.74,0.12,0.06", id="goal-inside-the-body")],
)
def test_a_goal_the_arm_cannot_reach_exits_1(models, capsys, goal_shift):
    """The goal-change run cannot reach its goal: FAILED, and exit code 1 (it was 0)."""
    code, out, err = play(capsys, models["plain"], f"--goal-shift={goal_shift}", "--duration", "4")
    assert code == 1, out + err
    assert ": FAILED" in out
    goal_change = next(line for line in out.splitlines() if line.strip().startswith("goal_change"))
    assert "converged" not in goal_change
    assert "Traceback" not in err


def test_a_push_out_of_the_certified_region_warns_and_exits_1(models, capsys):
    """--push 1,0,0 takes the gripper out of a cdsp-sd model's region: the warning is printed, exit 1."""
    code, out, err = play(capsys, models["sd"], "--push", "1,0,0")
    assert code == 1, out + err
    warnings = [line for line in err.splitlines() if "warning" in line]
    assert len(warnings) == 1, err
    assert warnings[0].startswith("cdsp play: warning: push run:") and "certified region" in warnings[0]
    assert ": FAILED" in out and "outside the cdsp-sd model's certified region" in out
    assert "Traceback" not in err


def test_the_same_cdsp_sd_model_inside_its_region_exits_0(models, capsys):
    """Without the big push the cdsp-sd model stays certified: exit 0 and no warning."""
    code, out, err = play(capsys, models["sd"])
    assert code == 0, out + err
    assert "warning" not in err


@pytest.mark.parametrize("content", ["not json at all", '{"format": "cdsp-primitive"}'])
def test_a_bad_model_file_exits_2(tmp_path, capsys, content):
    """An unreadable model file is bad input: exit 2, one line naming the file."""
    path = tmp_path / "bad.json"
    path.write_text(content)
    code, out, err = play(capsys, path)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in err


def test_an_unreachable_start_exits_2(models, capsys):
    """A --start the arm cannot reach is bad input (exit 2), reported in one line."""
    code, out, err = play(capsys, models["plain"], "--start", "3,0,0")
    assert code == 2
    lines = err.strip().splitlines()
    assert "cannot be reached" in lines[-1] and "Traceback" not in err


def test_html_destination_is_checked_before_playing(models, tmp_path, capsys):
    """--html naming a folder or a file in a missing folder: exit 2 before any run, naming the path."""
    for html in (tmp_path, tmp_path / "missing" / "play.html"):
        code, out, err = play(capsys, models["plain"], "--html", html)
        assert code == 2 and out == ""
        assert f"--html {html}:" in err and "playing" not in err and ".tmp" not in err


def test_help_states_the_exit_codes(capsys):
    """cdsp play --help and cdsp demo --help say what 0, 1 and 2 mean."""
    for command in (["play", "--help"], ["demo", "--help"], ["demo", "draw", "--help"]):
        assert main(command) == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "Exit codes: 0 every run" in text and "1 a run did not" in text and "2 bad input" in text


def test_an_event_after_the_end_is_refused(models, capsys):
    """--event-time at or after --duration: the push and goal change would never happen (exit 2)."""
    code, out, err = play(capsys, models["plain"], "--event-time", "5", "--duration", "5")
    assert code == 2 and out == ""
    assert "--event-time 5 s is not before --duration 5 s" in err


def test_a_duration_beyond_the_cap_is_refused(models, capsys):
    """--duration 1e9 would record ticks for days: a usage error (exit 2) instead."""
    code, out, err = play(capsys, models["plain"], "--duration", "1e9")
    assert code == 2 and "--duration: expected at most 600 s" in err


def test_a_warped_position_model_plays(tmp_path, capsys):
    """A cdsp-warp 3-D model is played like any position model (its velocity is J^-1 f in the tick)."""
    model = cdsp.fit(reach_demonstrations(), method="cdsp-warp", n_components=2,
                     warp_options={"keep_plain": False, "steps": 10})  # fmt: skip
    assert model.warp.n_steps > 0
    code, out, err = play(capsys, cdsp.save(model, tmp_path / "reach_warp.json"))
    assert code == 0, out + err
    assert ": OK" in out and "Traceback" not in err
