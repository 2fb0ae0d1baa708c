"""The command line's parser loads no heavy package, names an unknown command, and names the
option that fixes a library error (timings are in benchmarks/cli_startup.py, not here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cdsp.cli import build_parser, main
from cdsp.cli._flags import KEYWORD_FLAGS, flags_for, with_flags

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("casadi", "scipy", "sklearn", "matplotlib", "pinocchio", "meshcat", "movement_primitives", "numpy",
         "torch", "cdsp.learn", "cdsp.bench.lasa", "cdsp.bench.intent")  # fmt: skip


def test_building_every_parser_imports_no_heavy_package():
    """In a fresh interpreter: cdsp.cli, its parser and every sub-parser's --help, then sys.modules."""
    code = (
        "import sys, contextlib, io\n"
        "import cdsp.cli\n"
        "parser = cdsp.cli.build_parser()\n"
        "for words in ([], ['fit'], ['info'], ['rollout'], ['export'], ['play'], ['demo'], ['demo', 'draw'], ['demo', 'pour'],\n"
        "              ['bench'], ['bench', 'lasa'], ['bench', 'orientation'], ['bench', 'robottasks'], ['bench', 'intent']):\n"
        "    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):\n"
        "        parser.parse_args([*words, '--help'])\n"
        f"print(sorted(m for m in sys.modules if any(m == h or m.startswith(h + '.') for h in {HEAVY!r})))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert json.loads(done.stdout.strip().replace("'", '"')) == []


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--bogus"], "cdsp: error: unknown command '--bogus'; expected one of: fit, info, rollout, export, play, demo, bench, library, tune"),
        (["bogus"], "cdsp: error: unknown command 'bogus'; expected one of: fit, info, rollout, export, play, demo, bench, library, tune"),
        (["bench", "--bogus"], "cdsp bench: error: unknown suite '--bogus'; expected one of: lasa, orientation, robottasks, intent"),
        (["demo", "juggle"], "cdsp demo: error: unknown demo 'juggle'; expected one of: draw, pour, pick_and_place, insert_wire"),
    ],
)
def test_an_unknown_command_is_named_with_the_commands_and_exits_2(argv, expected, capsys):
    assert main(argv) == 2
    assert expected in capsys.readouterr().err


def test_a_missing_command_still_says_so(capsys):
    assert main([]) == 2
    assert "the following arguments are required: COMMAND" in capsys.readouterr().err


def test_version_is_read_when_asked(capsys):
    import cdsp

    with pytest.raises(SystemExit):
        build_parser().parse_args(["--version"])
    assert capsys.readouterr().out == f"cdsp {cdsp.__version__}\n"


@pytest.mark.parametrize(
    ("message", "flags"),
    [
        ("x.npy: got (3, 200, 7); for other tables declare the columns, e.g. 't,px'", ["--columns"]),
        ("x.npy: no time column in columns px,py: declare a clock (a rate in Hz or a duration in s)", ["--rate or --duration"]),
        ("x.npy[0]: the demonstrations end at different goals: position spread 5.4; align the goals to move them", ["--align-goals"]),
        ("demonstrations end at different orientations: ...; pass align_goals=True to learn each", ["--align-goals"]),
        ("quaternion at sample 3 is not unit: norm 2; check the column order and units, or opt in to normalising",
         ["--convert-units", "--normalize-quaternions"]),
        ("the header says time is in ms, but time unit s was declared", ["--time-unit"]),
        ("Raise max_goal_spread (cdsp fit --max-goal-spread; inf for any) to align anyway", []),  # already named
        ("the file has a time column; do not declare a clock as well", []),
    ],
)
def test_library_messages_get_the_option_that_fixes_them(message, flags):
    options = set(build_parser()._subparsers._group_actions[0].choices["fit"]._option_string_actions)
    assert flags_for(message, options) == flags
    assert with_flags(message, options) == (f"{message} (fix with {', '.join(flags)})" if flags else message)


def test_only_the_running_commands_options_are_named():
    """cdsp demo pour has --duration but no --rate and no --align-goals."""
    message = "no time column: declare a clock (a rate in Hz or a duration in s); align the goals"
    assert flags_for(message, {"--duration", "--columns"}) == ["--duration"]


def test_every_flag_of_the_table_is_an_option_of_cdsp():
    parser = build_parser()
    options = set()
    stack = [parser]
    while stack:
        current = stack.pop()
        options |= set(current._option_string_actions)
        for action in current._subparsers._group_actions if current._subparsers else ():
            stack.extend(action.choices.values())
    assert {flag for flags, _ in KEYWORD_FLAGS.values() for flag in flags} <= options


def test_cdsp_fit_names_the_flags_it_needs(tmp_path, capsys):
    """A pose stack without declared columns, then without a clock, then with goals apart: each error names its flag."""
    rng = np.random.default_rng(0)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (3, 50, 1))
    x = np.cumsum(rng.normal(size=(3, 50, 3)), axis=1)
    np.save(tmp_path / "poses.npy", np.concatenate([x, q], axis=2))
    base = ["fit", str(tmp_path / "poses.npy"), "-o", str(tmp_path / "m.json")]
    assert main(base) == 2
    assert capsys.readouterr().err.rstrip().endswith("(fix with --columns)")
    assert main([*base, "--columns", "px,py,pz,qw,qx,qy,qz"]) == 2
    assert capsys.readouterr().err.rstrip().endswith("(fix with --rate or --duration)")
    assert main([*base, "--columns", "px,py,pz,qw,qx,qy,qz", "--duration", "5"]) == 2
    assert capsys.readouterr().err.rstrip().endswith("(fix with --align-goals)")
    assert not (tmp_path / "m.json").exists()
