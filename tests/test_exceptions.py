"""Errors derive from CdspError, keep their data, and survive pickling; the public API raises them."""

import functools
import pickle
from pathlib import Path

import numpy as np
import pytest

import cdsp
from cdsp import metrics
from cdsp.bench.lasa import run_lasa_benchmark
from cdsp.exceptions import (
    CdspError,
    CertificateError,
    DemonstrationError,
    MetricInputError,
    ModelFileError,
    SolverError,
)
from cdsp.io import register_kind
from cdsp.recordings import Preprocessing, UniformClock, read_recordings
from cdsp.spaces import quaternion

ERRORS = [
    (DemonstrationError("bad demo", index=3), {"index": 3}),
    (DemonstrationError("bad demo"), {"index": None}),
    (MetricInputError("bad input", argument="repro_x"), {"argument": "repro_x"}),
    (SolverError("ipopt failed", status="Invalid_Number_Detected", iterations=12),
     {"status": "Invalid_Number_Detected", "iterations": 12}),
    (CertificateError("not contracting", status="Maximum_Iterations_Exceeded",
                      worst_eigenvalue=0.25),
     {"status": "Maximum_Iterations_Exceeded", "worst_eigenvalue": 0.25}),
    (ModelFileError("corrupt", path="/tmp/model.json"), {"path": "/tmp/model.json"}),
]  # fmt: skip


@pytest.mark.parametrize(("error", "data"), ERRORS)
def test_error_keeps_message_and_data(error, data):
    """Each error derives from CdspError, keeps its message and exposes its data."""
    assert isinstance(error, CdspError)
    assert str(error) == error.args[0]
    for name, value in data.items():
        assert getattr(error, name) == value


@pytest.mark.parametrize(("error", "data"), ERRORS)
def test_error_survives_pickling(error, data):
    """An error sent back from a worker process keeps its type, message and data."""
    copy = pickle.loads(pickle.dumps(error))
    assert type(copy) is type(error)
    assert str(copy) == str(error)
    for name, value in data.items():
        assert getattr(copy, name) == value


@pytest.mark.parametrize("error_type", [DemonstrationError, MetricInputError])
def test_input_errors_are_value_errors(error_type):
    """Errors about bad input can also be caught as ValueError."""
    assert issubclass(error_type, ValueError)



# ----------------------------------------------------- the public API with bad arguments


@functools.cache
def _demos():
    from cdsp.datasets.lasa import load_lasa

    return tuple(load_lasa("Angle")[:2])


@functools.cache
def _model():
    """A small fitted 2-D model."""
    return cdsp.fit(list(_demos()), n_components=2, refine=False)


class _NotAPrimitive:
    pass


def _robots():
    import robots

    return robots


def _play_a_2d_model():
    from robots.baxter import BaxterArm
    from robots.playback import play

    play(BaxterArm("right"), _model(), duration=0.1)


_ANGLE = ["Angle"]
POUR = Path(__file__).resolve().parents[1] / "robots" / "demos" / "data" / "pour.npy"

#: (id, call): each call gets a bad argument and must raise a CdspError saying what is wrong.
BAD_CALLS = [
    ("fit: unknown method", lambda: cdsp.fit(list(_demos()), method="nope")),
    ("fit: no demonstrations", lambda: cdsp.fit([])),
    ("fit: non-integer n_components", lambda: cdsp.fit(list(_demos()), n_components=2.5)),
    ("fit: negative gamma", lambda: cdsp.fit(list(_demos()), gamma=-1.0)),
    ("Demonstration: time runs backwards", lambda: cdsp.Demonstration.from_positions([1.0, 0.0, 2.0], [[0, 0], [1, 1], [2, 2]])),
    ("load: missing file", lambda: cdsp.load("/nonexistent/model.json")),
    ("save: not a primitive", lambda: cdsp.save(_NotAPrimitive(), "/nonexistent/never.json")),
    ("register_kind: no to_dict", lambda: register_kind("mine", _NotAPrimitive)),
    ("register_kind: a taken kind", lambda: register_kind("position", cdsp.OrientationPrimitive)),
    ("velocity: wrong dimension", lambda: _model().velocity(np.zeros(3))),
    ("rollout: negative dt", lambda: _model().rollout([1.0, 2.0], -0.1, n_steps=3)),
    ("with_goal: wrong shape", lambda: _model().with_goal([1.0, 2.0, 3.0])),
    ("quaternion: not unit", lambda: quaternion.check_unit([1.0, 1.0, 0.0, 0.0])),
    ("metric: mismatched shapes", lambda: metrics.velocity_rmse(np.zeros((3, 2)), np.zeros((4, 2)))),
    ("UniformClock: neither rate nor duration", lambda: UniformClock()),
    ("UniformClock: negative rate", lambda: UniformClock(rate_hz=-1.0)),
    ("Preprocessing: unknown resample", lambda: Preprocessing(resample="sometimes")),
    ("Preprocessing: negative dt", lambda: Preprocessing(dt=-1.0)),
    ("read_recordings: missing file", lambda: read_recordings(["/nonexistent.csv"])),
    ("read_recordings: unknown kind", lambda: read_recordings([POUR], kind="velocity", columns="t,px,py,pz,qw,qx,qy,qz")),
    ("bench: unknown protocol", lambda: run_lasa_benchmark(_ANGLE, ["cdsp"], protocol="most")),
    ("bench: zero jobs", lambda: run_lasa_benchmark(_ANGLE, ["cdsp"], jobs=0)),
    ("bench: unknown method", lambda: run_lasa_benchmark(_ANGLE, ["nope"])),
    ("robots.playback.play: a 2-D model", _play_a_2d_model),
    ("robots.playback.Push: a time that is no number", lambda: _robots().Push("soon", gripper_displacement=[0.0, 0.0, 0.1])),
    ("robots.playback.GoalChange: a position that is no number", lambda: _robots().GoalChange(1.0, position="up")),
    ("robots.BaxterArm: unknown arm", lambda: _robots().BaxterArm("middle")),
    ("robots.BaxterArm: joint angles that are no numbers", lambda: _robots().BaxterArm("right").check_configuration("rest")),
]  # fmt: skip


@pytest.mark.parametrize("call", [call for _, call in BAD_CALLS], ids=[name for name, _ in BAD_CALLS])
def test_public_entry_points_raise_cdsp_errors(call):
    """Bad input to a public function raises a CdspError with a message (was ValueError, TypeError, AttributeError)."""
    with pytest.raises(CdspError) as error:
        call()
    assert str(error.value).strip()
