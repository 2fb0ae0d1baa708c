"""Public functions that forward ``**options`` name an unknown keyword and list the valid ones."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

import cdsp
from cdsp._keywords import check_keywords, keyword_names
from cdsp.exceptions import ParameterError
from cdsp.intent.camera import Camera
from cdsp.intent.gmmie import ReachingModel
from cdsp.recordings import read_recording, read_recordings

POUR = Path(__file__).resolve().parents[1] / "robots" / "demos" / "data" / "pour.npy"


def _valid(message: str) -> set[str]:
    return set(message.split("valid keywords: ", 1)[1].split(", "))


@pytest.mark.parametrize(
    ("call", "name", "expected"),
    [
        (lambda: read_recordings([POUR], duration=10), "read_recordings", {"clock", "columns", "preprocessing", "align_goals", "kind"}),
        (lambda: read_recording(POUR, duration=10), "read_recording", {"clock", "columns", "preprocessing", "align_goals"}),
        (lambda: cdsp.fit_orientation([], metod="cdsp"), "fit_orientation", {"method", "n_components", "timing", "align_goals"}),
        (lambda: cdsp.fit_pose([], metod="cdsp"), "fit_pose", {"method", "n_components", "hold_rate", "max_goal_spread"}),
        (lambda: ReachingModel.fit([], [], 0.1, metod="cdsp"), "ReachingModel.fit", {"n_components", "seed"}),
        (lambda: Camera.looking_at([1.0, 0.0, 0.0], [0.0, 0.0, 0.0], metod=1), "Camera.looking_at", {"focal", "width", "height"}),
    ],
    ids=["read_recordings", "read_recording", "fit_orientation", "fit_pose", "ReachingModel.fit", "Camera.looking_at"],
)
def test_an_unknown_keyword_is_a_parameter_error_naming_it_and_the_valid_ones(call, name, expected):
    with pytest.raises(ParameterError, match=re.escape(f"{name}() got an unknown keyword argument")) as info:
        call()
    message = str(info.value)
    assert "'duration'" in message or "'metod'" in message
    assert expected <= _valid(message), message


def test_the_hint_points_at_the_closest_keyword_and_the_valid_ones_are_sorted():
    with pytest.raises(ParameterError) as info:
        cdsp.fit_pose([], n_component=3, colour="red")
    message = str(info.value)
    assert "keyword arguments 'n_component' (did you mean 'n_components'?), 'colour';" in message
    valid = message.split("valid keywords: ")[1].split(", ")
    assert valid == sorted(valid)
    # a pose fit forwards the fit options but does its own goal alignment and output
    assert {"align_goals", "max_goal_spread", "verbose"} <= set(valid) and "demos" not in valid


def test_the_forwarded_keywords_are_the_inner_functions_keywords():
    with pytest.raises(ParameterError) as info:
        read_recordings([POUR], duration=10)
    reader = set(keyword_names(cdsp.recordings.load_recordings, exclude=("path",)))
    own = set(keyword_names(read_recordings, exclude=("paths",)))
    assert _valid(str(info.value)) == reader | own
    with pytest.raises(ParameterError) as info:
        cdsp.fit_orientation([], duration=10)
    assert set(keyword_names(cdsp.fit, exclude=("demos", "max_goal_spread"))) <= _valid(str(info.value))


def test_known_keywords_pass_the_check():
    check_keywords("f", {"a": 1}, ["a", "b"])
    check_keywords("f", [], [])
    demos, _ = read_recordings([POUR], columns="t,px,py,pz,qw,qx,qy,qz", align_goals=True)
    assert len(demos) == 6
