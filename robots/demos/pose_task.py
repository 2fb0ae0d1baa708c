"""What the pour, pick_and_place and insert_wire demos share: learn a pose primitive, play it.

1. Read the demonstrations: the task's shipped synthetic recordings
   (``robots/demos/data/<task>.npy``, made by ``demos/record_tasks.py``), or the user's own
   file with ``--data FILE`` (anything ``cdsp.recordings`` reads; a NumPy stack of 7 columns
   ``px,py,pz,qw,qx,qy,qz`` without time, like ``../shared/data/robottasks/pouring.npy``,
   gets a uniform clock of ``--duration`` seconds per demonstration).
2. Place them in the arm's workspace (``--robot``, default Baxter's right arm). Your own
   ``--data`` (and any ``--place none|x,y,z,yaw,scale``): the pose primitive is learned first,
   in the recordings' own units, then :func:`robots.placement.place` (units, a turn about the
   vertical, a scale within ``--extent``, the goal at the task's goal; the start, the goal, the
   demonstrated path and the learned primitive's reproductions, from the demonstrations' starts
   and through the push and the goal change below, checked reachable with a margin from the
   joint limits; its report printed) and the primitive plays through the placement
   (:class:`robots.placement.PlacedField`). The shipped recordings with ``--place auto`` (:func:`to_workspace`): one rigid motion and one uniform scale for all demonstrations, so that their common
   final position becomes the task's goal position for the arm's end effector, the whole
   motion fits in a ``--extent`` metre box, and the start and goal poses are reachable. The
   shipped recordings are written in the reference task frame (Baxter's right arm: the motion
   is the identity there); for another arm they are first moved as its task workspace says
   (:meth:`robots.arm.Arm.task_pose`: translated, scaled, the same turns of its own tool).
3. Learn a pose primitive with ``cdsp.learn.pose.fit_pose`` (position and orientation primitives,
   each with its contraction certificate): the shipped recordings after step 2, your ``--data`` before it.
4. Play it three times from the first demonstration's start (:mod:`robots.scenarios`):
   plain, with a 10 cm push at 35 % of the demonstration's duration, and with a goal change
   (5 cm towards the middle of the workspace and 0.1 rad about the vertical) at that moment;
   write the HTML file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from cdsp.data.pose_demonstration import PoseDemonstration
from cdsp.exceptions import CdspError, ParameterError
from cdsp.learn.pose import fit_pose
from cdsp.recordings import UniformClock, read_recordings
from cdsp.spaces import quaternion as quat
from robots.arm import Arm, load_arm
from robots.arms import REFERENCE_ORIGIN
from robots.demo_scene import scene_options
from robots.demos import options
from robots.demos.compiled import check_compiler, compiled_library, tick_field
from robots.demos.compiled import describe as describe_compiled
from robots.placement import Motion, PlacedField, Runs, parse_place, place
from robots.playback import reach
from robots.scenarios import run_demo, summary
from robots.synthetic_tasks import COLUMNS, TASKS

DATA_DIR = Path(__file__).parent / "data"
PUSH = (0.0, 0.06, 0.08)  # [m], 10 cm
GOAL_SHIFT = 0.05  # [m], towards the middle of the workspace
WORKSPACE_MIDDLE = REFERENCE_ORIGIN  # [m], the reference task frame (Baxter's right arm, base frame)
GOAL_TURN = 0.1  # [rad] about the vertical


add_arguments = options.add_pose_arguments


def _columns_of(path: Path) -> str | None:
    if path.suffix.lower() != ".npy":
        return None
    try:
        width = np.load(path, mmap_mode="r").shape[-1]
    except (OSError, ValueError, IndexError):
        return None  # the reader reports what is wrong with the file
    return {8: COLUMNS, 7: "px,py,pz,qw,qx,qy,qz"}.get(width)


def read_demonstrations(path: Path, columns: str | None, duration: float, *, align_goals: bool = False) -> list[PoseDemonstration]:
    """Pose demonstrations of a file (see the module docstring for the defaults).

    ``align_goals`` moves demonstrations that end at slightly different poses onto their mean
    final pose (``cdsp.recordings``); the shipped recordings share their goal exactly.
    """
    columns = columns or _columns_of(path)
    reader: dict = {"columns": columns} if columns else {}
    if columns and not columns.startswith("t,"):
        reader["clock"] = UniformClock(duration_s=duration)
    demos, _ = read_recordings([path], kind="pose", align_goals=align_goals, **reader)
    return list(demos)


def _moved(demos: list[PoseDemonstration], rotation: np.ndarray, goal_position: np.ndarray, scale: float) -> list[PoseDemonstration]:
    matrix = quat.to_matrix(rotation)
    return [
        PoseDemonstration.from_arrays(
            d.t, goal_position + scale * (d.position - d.goal_position) @ matrix.T,
            quat.multiply(rotation, d.quaternion), normalize=True, label=d.label,
        )  # fmt: skip
        for d in demos
    ]


def in_task_workspace(arm: Arm, demos: list[PoseDemonstration]) -> list[PoseDemonstration]:
    """Demonstrations written in the reference task frame (the shipped ones) moved into ``arm``'s (:meth:`Arm.task_pose`)."""
    out = []
    for d in demos:
        position, quaternion = arm.task_pose(d.position, d.quaternion)
        out.append(PoseDemonstration.from_arrays(d.t, position, quaternion, normalize=True, label=d.label))
    return out


def to_workspace(
    arm: Arm, demos: list[PoseDemonstration], goal_position: np.ndarray, goal_quaternion: np.ndarray, extent: float
) -> tuple[list[PoseDemonstration], float, str]:
    """Move the demonstrations rigidly (and scale them) into the arm's workspace.

    ``p' = g + s R (p - p_goal)``, ``q' = R q``: one rotation ``R``, one uniform scale
    ``s = min(1, extent / size)`` and the translation that puts the common final position at
    the task's goal position ``g``. A rigid motion keeps the shape of the motion and the
    orientation change along it. ``R`` is the first candidate for which the gripper can
    reach both the goal pose and the first demonstration's start pose: first the rotation
    that takes the recorded final orientation onto the task's goal orientation (exact for
    the shipped recordings: the identity), then the recorded orientations as they are,
    each also turned about the vertical in steps of 30 degrees (the recording robot's base
    may face another way than this arm's).

    Returns:
        the moved demonstrations, the scale s, and a description of the rotation chosen.

    Raises:
        ParameterError: no candidate makes both poses reachable.
    """
    points = np.concatenate([d.position for d in demos])
    size = float(np.max(np.ptp(points, axis=0)))
    scale = min(1.0, extent / size) if size > 0 else 1.0
    align = quat.multiply(goal_quaternion, quat.conjugate(demos[0].goal_quaternion))
    first = demos[0]
    for base_name, base in (("goal orientation aligned", align), ("recorded orientations", quat.IDENTITY)):
        for step in range(12):
            yaw = step * np.pi / 6
            rotation = quat.multiply(quat.from_rotation_vector([0.0, 0.0, yaw]), base)
            start = goal_position + scale * quat.to_matrix(rotation) @ (first.start_position - first.goal_position)
            at_goal = reach(arm, goal_position, quat.multiply(rotation, first.goal_quaternion))
            if not at_goal.converged:
                continue
            at_start = reach(arm, start, quat.multiply(rotation, first.start_quaternion), at_goal.q[-1])
            if at_start.converged:
                return _moved(demos, rotation, goal_position, scale), scale, f"{base_name}, turned {np.degrees(yaw):.0f} deg about the vertical"
    raise ParameterError(
        f"the demonstrations cannot be placed in the workspace of {arm.title}: for no tried rotation can its "
        f"{arm.frame_name} reach both their goal pose and their start pose (try a smaller --extent)"
    )


def moved_goal(arm: Arm, goal_position: np.ndarray, goal_quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The goal-change run's goal: :data:`GOAL_SHIFT` towards the middle of ``arm``'s task workspace, :data:`GOAL_TURN` about the vertical."""
    turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, GOAL_TURN]), goal_quaternion)
    inwards = arm.task_pose(WORKSPACE_MIDDLE)[0] - goal_position
    return goal_position + GOAL_SHIFT * inwards / max(float(np.linalg.norm(inwards)), 1e-9), turned


def run_task(task_name: str, args: argparse.Namespace) -> int:
    """Run one pose demo with parsed options; returns the exit code."""
    task = TASKS[task_name]
    path = Path(args.data) if args.data else DATA_DIR / f"{task_name}.npy"
    options.check_out(args)
    place_mode = parse_place(args.place)  # a bad --place: one line, exit 2, before any work
    arm = load_arm(args.robot, args.arm)
    extent = 0.35 * arm.description.workspace.scale if args.extent is None else args.extent
    if not (extent > 0 and args.duration > 0):
        print(f"error: --extent and --duration must be positive, got {extent}, {args.duration}", file=sys.stderr)
        return 2
    try:
        check_compiler(args)
        demos = read_demonstrations(path, args.columns, args.duration, align_goals=args.data is not None)
    except CdspError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    goal_position, goal_quaternion = arm.task_pose(task.positions[-1], task.quaternions[-1])
    fit_options = {"n_components": (8,), "refine": False} if args.fast else {}
    placed = None  # your --data: the primitive is learned in the recordings' units and played through the placement
    try:
        tic = time.perf_counter()
        if args.data is None and place_mode == "auto":  # the shipped recordings are written in the reference task frame
            demos, scale, chosen = to_workspace(arm, in_task_workspace(arm, demos), goal_position, goal_quaternion, extent)
            placement = f"{chosen}, scale {scale:.3g}"
            primitive = fit_pose(demos, align_goals=False, **fit_options)
            fit_seconds = time.perf_counter() - tic
        else:  # the placement check follows the learned primitive's reproductions too (robots.placement)
            primitive = fit_pose(demos, align_goals=args.data is not None, **fit_options)
            fit_seconds = time.perf_counter() - tic
            runs = Runs(0.35 * demos[0].duration, np.array(PUSH), lambda p, q: moved_goal(arm, p, q))
            report = place(arm, Motion.of_demonstrations(demos, primitive=primitive, runs=runs), place_mode,
                           goal_position=goal_position, goal_quaternion=goal_quaternion, extent=extent)  # fmt: skip
            print(report)
            if not report.reachable and place_mode == "auto":
                raise ParameterError(f"the demonstrations cannot be placed in the workspace of {arm.title}: {report.reason} "
                                     f"({'; '.join(f'{n} {why}' for why, n in report.rejected.items())}); "
                                     "try a smaller --extent or --place x,y,z,yaw,scale")  # fmt: skip
            if not report.reachable and report.mode == "none" and report.units_hint:  # not a "singular posture"
                raise ParameterError(f"{arm.title} cannot reach the recordings as they are ({report.reason.split('; ')[-1]}): "
                                     f"{report.units_hint}; or --place auto")  # fmt: skip
            placed = report.placement
            demos = placed.apply(demos)
            placement = f"--place {placed.spec()}"
    except CdspError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    goal_p, goal_q = primitive.goal_position, primitive.goal_quaternion
    if placed is not None:
        goal_p, goal_q = placed.apply_position(goal_p), placed.apply_quaternion(goal_q)
    new_goal, turned = moved_goal(arm, goal_p, goal_q)
    html = None if args.no_html else Path(args.out) / f"{task_name}.html"
    try:
        compiled = None if not args.compiled else compiled_library(primitive)
        field = primitive if compiled is None else tick_field(compiled[0], primitive, timed=not args.untimed_field)
        field = field if placed is None else PlacedField(field, placed)
        result = run_demo(
            f"{task_name} ({task.description}) on {arm.title}", arm, field, demos[0].start_position, demos[0].start_quaternion,
            event_time=0.35 * demos[0].duration, push=np.array(PUSH),
            new_goal_position=new_goal, new_goal_quaternion=turned,
            html=html, demonstrations=[d.position for d in demos], max_faces=800 if args.fast else 3000,
            timed=not args.untimed_field,
            **scene_options(arm, task=task_name, method=primitive.method, names=(args.data and Path(args.data).stem, task_name),
                            start=(demos[0].start_position, demos[0].start_quaternion),
                            goal=(field.goal_position, field.goal_quaternion), live=getattr(args, "live_view", None)),
        )  # fmt: skip
    except CdspError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    source = f"{path}" + (" (synthetic recordings)" if args.data is None else "")
    print(f"learned a pose primitive from {len(demos)} demonstrations of {source} in {fit_seconds:.1f} s"
          f" (placed in the workspace of {arm.title}: {placement})")  # fmt: skip
    print(summary(result))
    if compiled is not None:
        print(describe_compiled(*compiled, timed=not args.untimed_field))
    options.print_saved(result, args)
    return 0 if result.ok else 1



def main_for(task_name: str, argv: list[str] | None, doc: str) -> int:
    """``main(argv)`` of one pose demo."""
    parser = argparse.ArgumentParser(prog=task_name, description=doc.split("\n\n")[0], epilog=options.EXIT_CODES)
    add_arguments(parser)
    return options.exit_code(lambda args: run_task(task_name, args), parser.parse_args(argv))
