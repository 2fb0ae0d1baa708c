"""Errors derive from CdspError, keep their data, and survive pickling."""

import pickle

import pytest

from cdsp.exceptions import (
    CdspError,
    CertificateError,
    DemonstrationError,
    MetricInputError,
    ModelFileError,
    SolverError,
)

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
