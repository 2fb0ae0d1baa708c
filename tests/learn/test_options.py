"""Tests of cdsp.learn.options: the state-dependent options, their defaults and checks."""

from __future__ import annotations

import dataclasses

import pytest

from cdsp.exceptions import ParameterError
from cdsp.learn import StateDependentOptions
from cdsp.learn.options import WarpOptions

#: The options of cdsp-sd's retired IPOPT path: refused as unknown, never silently ignored.
RETIRED = ("rounds", "smoothing", "max_iter", "max_seconds", "n_bases", "sharpness", "group_size", "per_component",
           "active_threshold", "blends", "alternations")  # fmt: skip


@pytest.mark.parametrize(
    "options, name",
    [
        ({"demo_points": 2.5}, "demo_points"),
        ({"demo_points": "40"}, "demo_points"),
        ({"max_solves": True}, "max_solves"),
        ({"spare_points": -1}, "spare_points"),
        ({"convex_steps": -1}, "convex_steps"),
        ({"convex_seconds": float("nan")}, "convex_seconds"),
        ({"convex_seconds": 0.0}, "convex_seconds"),
        ({"metric_bandwidth": "wide"}, "metric_bandwidth"),
        ({"correction_copies": 1.5}, "correction_copies"),
        ({"field_margin": -0.1}, "field_margin"),
        ({"background_rate": 0.25}, "background_rate"),
    ],
)
def test_every_state_dependent_option_is_checked(options, name):
    """A badly typed or out-of-range option is a ParameterError naming it."""
    with pytest.raises(ParameterError, match=f"option {name} must be"):
        StateDependentOptions.from_value(options).resolved(2)


def test_dimension_defaults_are_filled_in():
    """region_points and check_per_axis default by dimension; given values are kept."""
    two, three = StateDependentOptions().resolved(2), StateDependentOptions().resolved(3)
    assert (two.region_points, two.check_per_axis) == (96, 160)
    assert (three.region_points, three.check_per_axis) == (192, 36)
    assert StateDependentOptions(check_per_axis=24).resolved(3).check_per_axis == 24


def test_options_come_from_none_a_dict_or_themselves():
    """None gives the defaults, a dict some of them, the options pass through; anything else is refused."""
    assert StateDependentOptions.from_value(None) == StateDependentOptions()
    assert StateDependentOptions.from_value({"convex_steps": 3}).convex_steps == 3
    options = StateDependentOptions(max_solves=4)
    assert StateDependentOptions.from_value(options) is options
    with pytest.raises(ParameterError, match="expected state-dependent options"):
        StateDependentOptions.from_value([("convex_steps", 3)])
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.max_solves = 5


def test_the_retired_options_are_gone():
    """The retired IPOPT path's options are no fields any more, and a dict naming one is refused."""
    names = {f.name for f in dataclasses.fields(StateDependentOptions)}
    assert not names & set(RETIRED) and len(names) == 22
    for name in RETIRED:
        with pytest.raises(ParameterError, match="unknown state-dependent option"):
            StateDependentOptions.from_value({name: 1})


def test_the_warp_options_recorded_in_a_model_leave_out_how_the_fit_ran():
    """``threads`` changes how a cdsp-warp fit runs, not the model: a model file does not record it, every other option it does."""
    recorded = WarpOptions(threads=1).to_dict()
    assert "threads" not in recorded and recorded == WarpOptions(threads=2).to_dict()
    assert set(recorded) == {f.name for f in dataclasses.fields(WarpOptions)} - {"threads"}
    assert WarpOptions.from_value(recorded) == WarpOptions()  # a recorded set of options fits the same model again
