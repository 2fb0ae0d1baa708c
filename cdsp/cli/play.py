"""``cdsp play MODEL --robot baxter|panda|ur5 --html out.html``: play a saved primitive on a simulated robot.

The robot side lives in the separate ``robots`` package (Pinocchio, IK, meshcat); it is
imported inside the command only, so ``cdsp`` itself never depends on it; without cdsp's
``robots`` extra the command says to install it.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cdsp._argument_types import positive_float
from cdsp.cli._common import (
    EXIT_FAILED,
    EXIT_OK,
    PLAYBACK_EXIT_CODES,
    _progress,
    _vec,
    check_destination,
)
from cdsp.cli._live import add_live_arguments, run_live
from cdsp.exceptions import UsageError

if TYPE_CHECKING:
    import numpy as np


def _robot_names() -> tuple[str, ...]:
    """The ``--robot`` names (robots.arms, which imports nothing heavy); Baxter alone without the robots extra."""
    try:
        from robots.arms import ROBOT_NAMES
    except ImportError:  # MissingExtraError too: the command then says what to install
        return ("baxter",)
    return ROBOT_NAMES

#: Default --extent of a 2-D position model [m] (the draw demo's --size), times the arm's task scale.
DRAWING_EXTENT = 0.2

#: Longest run --duration accepts [s]: 100 Hz ticks are recorded, and a run that cannot converge
#: runs to the end (about 20 s of computing per 600 s simulated, times three runs).
MAX_DURATION = 600.0


def register(commands: Any) -> None:
    """Add this subcommand to the ``cdsp`` sub-parsers."""
    play = commands.add_parser(
        "play",
        help="play a saved pose primitive on a simulated robot and write an HTML animation",
        description="Play a saved model in closed loop on a simulated arm (Baxter, Franka Panda or UR5) three times "
        "(plain, pushed, with a goal change at --event-time) and write a standalone meshcat "
        "HTML animation. The model is first placed in the arm's workspace (--place: units, turn about the vertical, "
        "scale, position, checked on its own reproductions; the placement and why are printed). Models play as learned "
        "(each tick takes the step the model's rollout takes, time law included; --untimed-field for the field alone); "
        "a 3-D position model holds the start orientation, a 2-D one is drawn on a table with the tool pointing down. "
        "A cdsp-sd model is certified on a region only: a start or a push "
        "that takes the gripper out of it prints a warning, and that run counts as failed.",
        epilog=f"{PLAYBACK_EXIT_CODES} Negative vector values work with '=': --start=-0.1,0.5,0.3.",
    )
    play.add_argument("model", type=Path,
                      help="model file written by 'cdsp fit' (a pose model, or a 2-D or 3-D position model, in any units: see --place)")
    add_robot_arguments(play)
    add_place_argument(play, "auto: a model in metres the arm reaches as it is plays there, else its units are "
                             "guessed and a turn, scale and position searched (a 2-D model: on the table)")
    play.add_argument("--extent", type=positive_float, default=None, metavar="M",
                      help=f"largest extent of the placed motion [m] (default: true size; a 2-D model "
                           f"{DRAWING_EXTENT:g} m, the draw demo's drawing)")
    play.add_argument("--html", type=Path, default=None, metavar="FILE", help="write the animation here")
    play.add_argument("--start", type=_vector3, default=None, metavar="X,Y,Z",
                      help="start position [m] (default: 0.1 m from the goal along +z and -y; a pose model placed from "
                           "other units: the far end of its demonstrated region, placed)")
    play.add_argument("--start-quaternion", type=_quaternion, default=None, metavar="W,X,Y,Z",
                      help="start orientation (default: the goal orientation)")
    play.add_argument("--event-time", type=positive_float, default=1.0, metavar="S",
                      help="time of the push and of the goal change [s] (default 1)")
    # text defaults, converted by the type when the option is not given: the parser loads no numpy
    play.add_argument("--push", type=_vector3, default="0,0,0.05", metavar="DX,DY,DZ",
                      help="gripper push of the second run [m] (default 0,0,0.05)")
    play.add_argument("--goal-shift", type=_vector3, default="0,0.05,0", metavar="DX,DY,DZ",
                      help="goal change of the third run, relative to the goal [m] (default 0,0.05,0)")
    play.add_argument("--duration", type=_run_duration, default=20.0, metavar="S",
                      help=f"longest run [s] (default 20, at most {MAX_DURATION:g})")
    play.add_argument("--compiled", action="store_true",
                      help="evaluate the field in the control tick through its generated C code (cdsp export, "
                           "built with the system C compiler) instead of Python; the time law stays in Python "
                           "around it (with --untimed-field: the compiled field alone)")
    add_tick_arguments(play)
    add_live_arguments(play)
    play.set_defaults(handler=lambda args: run_live(_run_play, args, check=_check_play))  # fmt: skip


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """``--robot NAME`` and ``--arm right|left``: the options ``cdsp play`` and every ``cdsp demo`` share.

    The robot name is checked when the command runs (:func:`check_robot`), so that a wrong one
    is one line listing the choices (exit 2), not argparse's usage text.
    """
    parser.add_argument("--robot", default="baxter", metavar="NAME",
                        help=f"robot: {', '.join(_robot_names())} (default baxter; each from example-robot-data)")
    parser.add_argument("--arm", choices=("right", "left"), default=None,
                        help="which of Baxter's arms (default right); the other robots have one")  # fmt: skip


def add_place_argument(parser: argparse.ArgumentParser, auto: str) -> None:
    """``--place auto|none|x,y,z,yaw,scale`` (checked when the command runs: a bad value is one line, exit 2)."""
    parser.add_argument("--place", default="auto", metavar="auto|none|X,Y,Z,YAW,SCALE",
                        help=f"where the recordings go in the arm's workspace (robots.placement): {auto}; none: as "
                             "recorded (metres, the arm's base frame); X,Y,Z,YAW,SCALE: the goal at X,Y,Z [m], turned "
                             "YAW degrees about the vertical, SCALE metres per recorded unit (0.01: centimetres at "
                             "true size). The placement chosen and why are printed (default auto)")  # fmt: skip


def parse_place(text: str) -> str | tuple[float, float, float, float, float]:
    """``--place``: ``auto``, ``none``, or ``x,y,z,yaw,scale`` (metres, degrees, metres per recorded unit).

    Raises:
        UsageError: anything else (one line, saying what is expected).
    """
    import math

    text = text.strip()
    if text in ("auto", "none"):
        return text
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 5 or not all(math.isfinite(v) for v in values) or values[4] <= 0:
        raise UsageError(f"--place {text!r}: expected auto, none, or x,y,z,yaw,scale (goal position [m], turn "
                         "about the vertical [deg], metres per recorded unit > 0, e.g. 0.6,-0.3,0.1,0,0.01)")  # fmt: skip
    return (values[0], values[1], values[2], values[3], values[4])


def check_extent(args: argparse.Namespace) -> None:
    """Refuse ``--extent`` with a placement it cannot change (``--place none`` or a given one): it would be ignored.

    Raises:
        UsageError: naming both options.
    """
    place = str(getattr(args, "place", "auto")).strip().lower()
    if getattr(args, "extent", None) is not None and place != "auto":
        raise UsageError(f"--extent applies with --place auto only (it bounds the scale the search chooses); with "
                         f"--place {args.place} the scale is given: drop --extent or use --place auto")  # fmt: skip


def check_robot(args: argparse.Namespace) -> None:
    """Refuse an unknown ``--robot`` (one line listing the choices) or an ``--arm`` the robot lacks, before any work.

    Raises:
        UsageError: naming the option and the valid values.
    """
    names = _robot_names()
    if args.robot not in names:
        raise UsageError(f"--robot {args.robot!r}: unknown robot; choose one of: {', '.join(names)}")
    from robots.arms import ROBOT_SIDES

    sides = ROBOT_SIDES[args.robot]
    if args.arm is not None and args.arm not in sides:
        two = [name for name in names if ROBOT_SIDES[name]]
        raise UsageError(f"--arm {args.arm}: the {args.robot} has one arm (--arm is for {', '.join(two)})")


def add_tick_arguments(parser: argparse.ArgumentParser) -> None:
    """``--untimed-field`` and ``--save-trajectory``: the options ``cdsp play`` and every ``cdsp demo`` share."""
    parser.add_argument("--untimed-field", action="store_true",
                        help="evaluate the untimed field (its twist, without the time law) in the control tick "
                             "instead of the primitive's rollout step: not what 'cdsp rollout' and the benchmarks run")
    parser.add_argument("--save-trajectory", type=trajectory_file, default=None, metavar="FILE",
                        help="write each run's joint trajectory (t, q, qdot), closed loop and toppra-retimed, to "
                             "FILE: one CSV file with a run column (.csv) or NumPy arrays (.npz)")  # fmt: skip


def trajectory_file(text: str) -> Path:
    """``--save-trajectory``: a file name ending in .csv or .npz (the format)."""
    path = Path(text)
    if path.suffix.lower() not in (".csv", ".npz"):
        raise argparse.ArgumentTypeError(f"expected a file name ending in .csv or .npz (the format), got {text!r}")
    return path


def _run_duration(text: str) -> float:
    value = positive_float(text)
    if value > MAX_DURATION:
        raise argparse.ArgumentTypeError(f"expected at most {MAX_DURATION:g} s, got {text}")
    return value


def _vector3(text: str) -> np.ndarray:
    return _numbers(text, 3)


def _quaternion(text: str) -> np.ndarray:
    import numpy as np

    q = _numbers(text, 4)
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise argparse.ArgumentTypeError(f"expected a unit quaternion w,x,y,z, got norm {np.linalg.norm(q):.4g}")
    return q / np.linalg.norm(q)


def _numbers(text: str, size: int) -> np.ndarray:
    import numpy as np

    try:
        values = np.array([float(part) for part in text.split(",") if part.strip()])
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {size} comma-separated numbers, got {text!r}") from None
    if values.shape != (size,) or not np.all(np.isfinite(values)):
        raise argparse.ArgumentTypeError(f"expected {size} finite comma-separated numbers, got {text!r}")
    return values


def _check_play(args: argparse.Namespace) -> Any:
    """The options' checks before any work (one line, exit 2); returns the parsed ``--place``.

    Raises:
        UsageError: naming the option.
        CompilerError: ``--compiled`` without a C compiler.
    """
    check_robot(args)
    check_extent(args)
    if args.event_time >= args.duration:
        raise UsageError(f"--event-time {args.event_time:g} s is not before --duration {args.duration:g} s: "
                         "the push and the goal change would never happen")  # fmt: skip
    if args.html is not None:
        check_destination(args.html, "--html", example="play.html")
    if args.save_trajectory is not None:
        check_destination(args.save_trajectory, "--save-trajectory", example="runs.csv")
    if args.compiled:  # no C compiler: one line, before any work
        from cdsp.export.compiler import find_compiler

        find_compiler()
    return parse_place(args.place)


def _run_play(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np

    from cdsp.io import load

    place_mode = _check_play(args)
    primitive = load(args.model)
    # Without the robots extra, importing robots raises MissingExtraError (exit 2, one line).
    from cdsp.primitives.pose import PosePrimitive
    from cdsp.primitives.position import PositionPrimitive
    from cdsp.primitives.warped import WarpedPrimitive
    from cdsp.spaces import quaternion as quat
    from robots.arm import load_arm
    from robots.demo_scene import scene_options
    from robots.fields import HeldOrientation, PlanarField
    from robots.scenarios import run_demo, save_trajectories, summary

    position = isinstance(primitive, (PositionPrimitive, WarpedPrimitive))
    if not isinstance(primitive, PosePrimitive) and not (position and primitive.dim in (2, 3)):
        what = f"{primitive.dim}-D position" if position else type(primitive).__name__
        raise UsageError(f"{args.model}: cdsp play plays pose models and 2-D or 3-D position models, got a {what} model")
    # --compiled: the tick evaluates the generated C code (the same field, to rounding) instead of NumPy;
    # the time law (plain Python arithmetic on the field's values) runs around it unless --untimed-field
    library = _compiled(primitive) if args.compiled else None
    field = primitive if library is None else _compiled_field(library, primitive, timed=not args.untimed_field)
    arm = load_arm(args.robot, args.arm)
    from robots.placement import PLANE_AXES, Motion, PlacedField, Runs, place

    runs = Runs(args.event_time, args.push, lambda p, q: (p + args.goal_shift, None))
    held = goal_position = None
    extent = args.extent
    if position:  # the orientation is held: the start orientation given, else the tool's at the neutral posture (2-D: pen down)
        planar = primitive.dim == 2
        held = (args.start_quaternion if args.start_quaternion is not None else
                arm.down_quaternion if planar else arm.forward_kinematics(arm.neutral)[1])  # fmt: skip
        if planar:  # a drawing: on the draw demo's table, --extent across (default the draw demo's --size)
            from robots.demos.draw import TABLE_CENTER

            goal_position = arm.task_pose(TABLE_CENTER)[0]
            extent = DRAWING_EXTENT * arm.description.workspace.scale if extent is None else extent
            field = PlanarField(field, np.zeros(3), np.array(PLANE_AXES), scale=1.0)
        field = HeldOrientation(field, held)
    motion = Motion.of_primitive(primitive, arm, runs=runs, held_quaternion=held)
    report = place(arm, motion, place_mode, goal_position=goal_position, goal_quaternion=held, extent=extent)
    if goal_position is not None and place_mode != "none":  # a drawing is scaled to --extent: its units do not matter
        report = dataclasses.replace(report, units_hint=None)
    _progress(str(report))
    if not report.reachable and place_mode == "auto":
        report = place(arm, motion, "none")  # no placement passed: play it as it is
        _progress("  no placement passed the check: playing the model as it is")
    if not report.reachable and report.mode == "none" and report.units_hint:  # not a "singular posture"
        raise UsageError(f"{args.model}: {arm.title} cannot reach the model as it is ({report.reason.split('; ')[-1]}): "
                         f"{report.units_hint}; or --place auto")  # fmt: skip
    placed = report.placement if report.mode != "none" and not _is_identity(report.placement) else None
    if placed is not None:
        field = PlacedField(field, placed)
    goal_p, goal_q = field.goal_position, field.goal_quaternion
    if args.start is not None:
        start_p = args.start
    else:  # the start the placement checked (robots.placement.Motion.of_primitive), placed
        start_p = motion.positions[0] if placed is None else placed.apply_position(motion.positions[0])
    start_q = goal_q if args.start_quaternion is None else args.start_quaternion
    table = None
    if position and primitive.dim == 2:  # draw the table under the drawing
        where = report.placement
        low, high = motion.positions.min(axis=0), motion.positions.max(axis=0)
        size = where.factor * float(np.max(high - low)) + 0.15
        axes = quat.to_matrix(where.rotation) @ np.array(PLANE_AXES)
        table = (where.apply_position((low + high) / 2.0), axes, (size, size))
    _progress(f"playing {args.model} on {arm.title} ({arm.frame_name}) from {_vec(start_p)} m: plain, push "
              f"{_vec(args.push)} m and goal change at {args.event_time:g} s ...")
    result = run_demo(
        args.model.stem, arm, field, start_p, start_q, event_time=args.event_time, push=args.push,
        new_goal_position=goal_p + args.goal_shift, html=args.html, duration=args.duration,
        timed=not args.untimed_field, table=table,
        **scene_options(arm, task=args.model.stem, method=primitive.method, names=(args.model.stem,),
                        start=(start_p, start_q), goal=(field.goal_position, field.goal_quaternion),
                        live=getattr(args, "live_view", None)),
    )  # fmt: skip
    print(summary(result))
    if library is not None:
        around = ("the untimed field alone" if args.untimed_field else
                  "the time law and the rollout step in Python around it (cdsp.export.compiled_primitive)")
        print(f"  field evaluated by the compiled C library {library.name} (CasADi-generated, cdsp export): {around}")
    if args.save_trajectory is not None:
        written = save_trajectories(result, args.save_trajectory)
        print(f"  trajectories: {written} (t, q, qdot of each run, closed loop and toppra-retimed)")
    return EXIT_OK if result.ok else EXIT_FAILED


def _is_identity(placement: Any) -> bool:
    """A placement that moves nothing (a model in metres kept where it is)."""
    import numpy as np

    moved = placement.apply_position(np.eye(3)) - np.eye(3)
    return bool(np.allclose(moved, 0.0, atol=1e-12) and np.allclose(placement.tool, [1.0, 0.0, 0.0, 0.0]))


def _compiled(primitive: Any) -> Any:
    """The primitive's field exported and built in a temporary folder (``--compiled``), loaded."""
    import time

    from cdsp.export import compile_primitive

    tic = time.perf_counter()
    library = compile_primitive(primitive, name="played")
    _progress(f"compiled the field to C ({', '.join(library.functions)}) in {time.perf_counter() - tic:.1f} s")
    return library


def _compiled_field(library: Any, primitive: Any, *, timed: bool) -> Any:
    """What the tick plays with ``--compiled``: the primitive on the compiled field (its time law in Python), or the field alone.

    The time law scales the field's velocity by a factor computed from the field's values and its
    metric (and pulls towards reproductions of the same field): evaluating the field in C and
    the law in Python is the timed primitive itself, to rounding (tests/robots/test_compiled_playback.py).
    """
    from cdsp.export import compiled_field, compiled_primitive

    return compiled_primitive(library, primitive) if timed else compiled_field(library)
