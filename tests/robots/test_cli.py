"""robots.cli.register adds ``demo`` with one sub-command per demo."""

from __future__ import annotations

import argparse

import pytest

from robots.cli import register
from robots.demos import DEMOS


@pytest.fixture()
def parser():
    parser = argparse.ArgumentParser(prog="cdsp")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_every_demo_is_a_subcommand_with_a_handler(parser):
    """Each of the four demos parses and carries a callable handler."""
    for name in DEMOS:
        args = parser.parse_args(["demo", name, "--fast", "--out", "x"])
        assert args.demo == name and callable(args.handler) and args.fast and args.out == "x"


def test_draw_options_and_unknown_shape(parser, capsys):
    """--shape takes LASA names only; an unknown one is a usage error (exit 2)."""
    assert parser.parse_args(["demo", "draw", "--shape", "GShape"]).shape == "GShape"
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["demo", "draw", "--shape", "Nope"])
    assert exit_info.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_pose_demo_accepts_data(parser):
    """The pose demos take --data FILE and --extent."""
    args = parser.parse_args(["demo", "pour", "--data", "pouring.npy", "--extent", "0.3"])
    assert args.data == "pouring.npy" and args.extent == 0.3


def test_handler_reports_a_missing_file_as_usage_error(parser, tmp_path, capsys):
    """A missing --data file: exit code 2 and a one-line message, no traceback."""
    args = parser.parse_args(["demo", "pour", "--data", str(tmp_path / "missing.npy"), "--no-html"])
    assert args.handler(args) == 2
    err = capsys.readouterr().err
    assert "no such demonstration file" in err and "Traceback" not in err


@pytest.mark.parametrize("place", ["none", "0.6,-0.2,0.1,0,0.005"])
def test_extent_with_a_placement_it_cannot_change_is_refused(place, capsys):
    """--extent only bounds the scale the automatic placement chooses: with another --place it would be ignored."""
    from cdsp.cli import main

    for command in (["demo", "pour"], ["play", "model.json"]):
        assert main([*command, "--place", place, "--extent", "0.3"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--extent applies with --place auto only" in err and "Traceback" not in err
