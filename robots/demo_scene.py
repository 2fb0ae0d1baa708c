"""What a demo's scene shows, in its HTML file and in the live view: the task, the runs, and their text.

:func:`add_task` puts the task into a :class:`robots.viewer.PlaybackScene` before any run: the
draw demo's table or the task's props (:mod:`robots.scene_props`), the demonstrations as grey
lines, the goal frame, the title (task, arm, method), the colour legend
(:data:`robots.viewer.COLORS`) and the camera framed on the task. :func:`add_run` adds one
run: its gripper path in its colour and its status line (converged, or FAILED and why, with
the final position and orientation errors). :func:`robots.scenarios.write_scene` (the HTML
file) and :class:`robots.live_view.LiveView` (while the runs go on) both build on them;
:func:`scene_options` is what the demos and ``cdsp play`` give them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from robots.arm import Arm
from robots.playback import PlaybackReport
from robots.scene_props import Prop, kind_of, task_props
from robots.viewer import COLORS, PlaybackScene

if TYPE_CHECKING:
    from robots.live_view import LiveView

#: Each run's colour, by run name (robots.scenarios.RUNS).
RUN_COLORS = {"playback": COLORS["reproduction"], "push": COLORS["push"], "goal_change": COLORS["goal_change"]}
#: The legend: what each colour of line is.
LEGEND = (
    ("demonstrations", COLORS["demonstration"]),
    ("reproduction (plain playback)", COLORS["reproduction"]),
    ("push (the pushed run)", COLORS["push"]),
    ("goal change (the run whose goal moves)", COLORS["goal_change"]),
)
#: The draw demo's table: ``(centre (3,), axes (3, 2), (width, depth))`` [m].
Table = tuple[np.ndarray, np.ndarray, tuple[float, float]]


def title_text(task: str, arm_title: str, method: str | None = None) -> str:
    """The scene's title: ``pour on Baxter's right arm, method cdsp``."""
    return f"{task} on {arm_title}" + ("" if method is None else f", method {method}")


def run_label(name: str) -> str:
    """A run's name as the page says it (``goal_change``: ``goal change``)."""
    return name.replace("_", " ")


def run_status(name: str, report: PlaybackReport) -> tuple[str, bool]:
    """One run's status line and whether it failed (the demos' exit code 1: robots.scenarios.DemoResult.ok)."""
    problems = [] if report.converged else [report.status]
    problems += ["joint limits broken"] if report.limit_violations() else []
    problems += ["left the certified region"] if report.left_certified_region else []
    verdict = "converged" if not problems else f"FAILED ({', '.join(problems)})"
    return (f"{run_label(name)}: {verdict} after {report.duration:.2f} s, final error "
            f"{1e3 * report.final_position_error:.2f} mm, {report.final_orientation_error:.4f} rad"), bool(problems)  # fmt: skip


def _task_points(
    props: Sequence[Prop], demonstrations: Sequence[np.ndarray], table: Table | None, poses: Sequence[Any]
) -> np.ndarray:
    """Every point the camera should see: props, demonstrations, the table's corners, the start and goal."""
    points = [np.asarray(d, dtype=np.float64).reshape(-1, 3) for d in demonstrations]
    points += [prop.corners() for prop in props]
    points += [np.asarray(position, dtype=np.float64).reshape(1, 3) for position in poses]
    if table is not None:
        center, axes, (width, depth) = table
        axes = np.asarray(axes, dtype=np.float64)
        points += [np.asarray(center) + axes @ [sx * width / 2.0, sy * depth / 2.0] for sx in (-1, 1) for sy in (-1, 1)]
    return np.vstack([np.reshape(p, (-1, 3)) for p in points])


def add_task(
    scene: PlaybackScene,
    *,
    title: str,
    start: tuple[Any, Any],
    goal: tuple[Any, Any],
    props: Sequence[Prop] = (),
    demonstrations: Sequence[np.ndarray] = (),
    table: Table | None = None,
) -> None:
    """The task in ``scene``, before any run (see the module docstring).

    Args:
        scene: the scene (its robot already there).
        title: the title (:func:`title_text`).
        start: the gripper's start pose ``(position (3,) [m], quaternion (4,))``.
        goal: the goal pose the runs start with (the goal frame).
        props: the task's props (:func:`robots.scene_props.task_props`).
        demonstrations: each (n, 3) [m], drawn as grey lines.
        table: the draw demo's table top.
    """
    if table is not None:
        scene.add_plane("top", *table)
    for prop in props:
        scene.add_prop(prop)
    for i, demo in enumerate(demonstrations):
        scene.add_line(f"demonstration_{i}", demo, color=COLORS["demonstration"], width=1.0)
    scene.add_frame("goal", *goal)
    scene.set_text("title", "task", title)
    for key, (label, color) in zip(("demonstration", *RUN_COLORS), LEGEND, strict=True):
        scene.set_text("legend", key, label, color=color)
    scene.frame(_task_points(props, demonstrations, table, [start[0], goal[0]]))


def add_run(scene: PlaybackScene, name: str, report: PlaybackReport) -> None:
    """One finished run in ``scene``: its gripper path and its status line."""
    scene.add_line(f"reproduction_{name}", report.position, color=RUN_COLORS[name], width=3.0)
    text, failed = run_status(name, report)
    scene.set_text("runs", name, text, color=RUN_COLORS[name], state="failed" if failed else "")


def scene_options(
    arm: Arm,
    *,
    task: str,
    method: str | None,
    names: Sequence[str | None] = (),
    start: tuple[Any, Any] | None = None,
    goal: tuple[Any, Any] | None = None,
    live: LiveView | None = None,
) -> dict[str, Any]:
    """What :func:`robots.scenarios.run_demo` shows of a demo or a played model: ``props``, ``title``, ``live``.

    The props are those of the first of ``names`` with a task's keyword (a recording's or a
    model's name first: ``bottle2shelf`` has a shelf; :func:`robots.scene_props.kind_of`),
    placed at ``start`` and ``goal``; none without them.
    """
    kind = kind_of(*names) if start is not None and goal is not None else None
    return {"props": task_props(kind, start, goal), "title": title_text(task, arm.title, method), "live": live}
