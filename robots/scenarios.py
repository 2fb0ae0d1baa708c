"""The three runs every demo shows: plain playback, a mid-motion push, a mid-motion goal change.

Each run starts from the same joint configuration (the gripper at the reproduction's start)
and plays the same field in closed loop; the push run displaces the gripper by
``push`` [m] at ``event_time``, the goal-change run moves the goal there. None of them
re-plans. Each tick runs the primitive's rollout step (its time law on the tick's clock,
restarted by the push and the goal change as in ``rollout``), or with ``timed=False`` the
untimed field (:func:`robots.playback.play`). :func:`write_scene` puts all three in one
meshcat HTML file (the robot animated through them in turn, the task's props, the
demonstrations and the three gripper paths as lines, the goal frame, the title, each run's
status and the legend: :mod:`robots.demo_scene`); with a :class:`robots.live_view.LiveView`
the runs are also streamed to a live meshcat view while they go on. :func:`summary` prints
what happened and :func:`save_trajectories` writes the runs' joint trajectories
(:mod:`robots.trajectories`).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cdsp.exceptions import ParameterError, RegionWarning
from robots.arm import Arm
from robots.demo_scene import Table, add_run, add_task
from robots.fields import TaskSpaceField
from robots.playback import GoalChange, PlaybackReport, Push, play, reach
from robots.retiming import RetimedPath, retime, retime_run
from robots.scene_props import Prop
from robots.trajectories import run_trajectories, write_trajectories
from robots.viewer import PlaybackScene

if TYPE_CHECKING:
    from robots.live_view import LiveView

#: Run names, in the order they are played and animated.
RUNS = ("playback", "push", "goal_change")


@dataclasses.dataclass(frozen=True, eq=False)
class DemoResult:
    """What a demo produced.

    Attributes:
        name: the demo.
        approach: the move from the untucked posture to the reproduction's start.
        reports: run name -> playback report (see :data:`RUNS`).
        retimed: toppra time-parameterisation of the plain playback's joint path.
        html: the HTML file written (None when not asked).
        html_bytes: its size.
    """

    name: str
    approach: PlaybackReport
    reports: dict[str, PlaybackReport]
    retimed: RetimedPath
    html: Path | None
    html_bytes: int

    @property
    def ok(self) -> bool:
        """Every run converged, no limit was broken at any tick, and no run left a cdsp-sd field's certified region.

        The demos' and ``cdsp play``'s exit code 0 (else 1): a run outside the certified
        region may reach the goal, but nothing guaranteed that it would.
        """
        return all(r.converged and not r.limit_violations() and not r.left_certified_region for r in self.reports.values())


def start_configuration(arm: Arm, position: Any, quaternion: Any, *, dt: float = 0.01) -> PlaybackReport:
    """Move from the untucked posture to a start pose; raises if the pose cannot be reached."""
    report = reach(arm, position, quaternion, dt=dt)
    if not report.converged:
        raise ParameterError(f"the reproduction's start pose at {np.round(np.asarray(position, dtype=float), 3).tolist()} m "
                             f"cannot be reached: {report.message}")  # fmt: skip
    return report


def run_three(
    arm: Arm,
    field: TaskSpaceField,
    q_start: np.ndarray,
    *,
    event_time: float,
    push: Any,
    new_goal_position: Any,
    new_goal_quaternion: Any | None = None,
    dt: float = 0.01,
    duration: float = 30.0,
    timed: bool = True,
    live: LiveView | None = None,
) -> dict[str, PlaybackReport]:
    """Play ``field`` from ``q_start`` three times: plain, pushed, with a goal change (``timed``: see :func:`play`).

    ``live``: each run is streamed to the live view while it goes on, its status shown when it ends.
    """
    events = {
        "playback": [],
        "push": [Push(event_time, gripper_displacement=push)],
        "goal_change": [GoalChange(event_time, position=new_goal_position, quaternion=new_goal_quaternion)],
    }
    reports = {}
    for name in RUNS:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RegionWarning)
            if live is not None:
                live.begin_run(name)
            reports[name] = play(arm, field, q_start, dt=dt, duration=duration, events=events[name], timed=timed,
                                 on_tick=None if live is None else live.tick)  # fmt: skip
            if live is not None:
                live.end_run(name, reports[name])
        for warning in caught:  # say which run it was
            message = f"{name} run: {warning.message}" if issubclass(warning.category, RegionWarning) else warning.message
            warnings.warn(message, warning.category, stacklevel=2)
    return reports


def write_scene(
    arm: Arm,
    reports: dict[str, PlaybackReport],
    path: str | Path,
    *,
    demonstrations: Sequence[np.ndarray] = (),
    approach: PlaybackReport | None = None,
    table: Table | None = None,
    props: Sequence[Prop] = (),
    title: str | None = None,
    max_faces: int = 3000,
) -> Path:
    """Write the standalone HTML file of a demo.

    Args:
        arm: the arm.
        reports: the runs (animated in :data:`RUNS` order after ``approach``).
        path: the HTML file.
        demonstrations: each (n, 3) [m], drawn as grey lines.
        approach: the move to the start pose, animated first (carried props wait at their start pose).
        table: ``(center (3,), axes (3, 2), (width, depth))`` of a table top to draw.
        props: the task's props (:func:`robots.scene_props.task_props`).
        title: the page's title (task, arm, method: :func:`robots.demo_scene.title_text`); default the arm's.
        max_faces: triangle budget per robot mesh.
    """
    scene = PlaybackScene(arm, max_faces=max_faces)
    first = reports[RUNS[0]]
    page_title = None if title is None else f"cdsp: {title}"  # None: the scene's own (PlaybackScene.page_title)
    title = title or f"{arm.title} playback"
    add_task(scene, title=title, start=(first.position[0], first.quaternion[0]),
             goal=(first.goal_position[0], first.goal_quaternion[0]), props=props, demonstrations=demonstrations,
             table=table)  # fmt: skip
    for name in RUNS:
        if name in reports:
            add_run(scene, name, reports[name])
    sequence = ([approach] if approach is not None else []) + [reports[n] for n in RUNS if n in reports]
    scene.animate(sequence, carried_from=0 if approach is None else 1)
    return scene.save_html(path, title=page_title)


def summary(result: DemoResult) -> str:
    """A few lines: per run, status and final errors; limits; tick time; toppra; HTML size."""
    lines = [f"{result.name}: {'OK' if result.ok else 'FAILED'}"]
    for name, report in result.reports.items():
        broken = report.limit_violations()
        lines.append(
            f"  {name:<12} {report.status:<11} {report.duration:6.2f} s  final error "
            f"{1e3 * report.final_position_error:6.2f} mm {report.final_orientation_error:7.4f} rad  "
            f"limits {'kept' if not broken else 'BROKEN: ' + '; '.join(broken)}"
            + (f"  [{'; '.join(report.events)}]" if report.events else "")
        )
        if not report.converged:
            lines.append(f"    {report.message}")
        if report.left_certified_region:
            outside = report.outside_certified_region
            lines.append(f"    outside the cdsp-sd model's certified region at {int(outside.sum())} of {outside.size} "
                         "ticks: the contraction certificate does not cover this run")  # fmt: skip
    ticks = np.concatenate([r.tick_seconds for r in result.reports.values()])
    what = "timed primitive" if all(r.timed for r in result.reports.values()) else "untimed field"
    lines.append(f"  control tick (FK + {what} + IK): median {1e6 * np.median(ticks):.0f} us over {ticks.size} ticks")
    lines.append(
        f"  toppra: the playback's joint path takes {result.retimed.duration:.2f} s under the velocity and "
        f"acceleration limits (closed loop took {result.reports['playback'].duration:.2f} s)"
    )
    if result.html is not None:
        lines.append(f"  HTML: {result.html} ({result.html_bytes / 1e6:.1f} MB), open it in a browser")
    return "\n".join(lines)


def save_trajectories(result: DemoResult, path: str | Path) -> Path:
    """Write each run's joint trajectory, closed loop and toppra-retimed, to ``path`` (.csv or .npz, :mod:`robots.trajectories`).

    The plain playback's retimed trajectory is ``result.retimed``; the pushed and goal-changed
    runs are retimed here (:func:`robots.retiming.retime_run`: a pushed run piece by piece).

    Raises:
        ParameterError: a bad suffix.
        SolverError: toppra found no parameterisation of a run.
    """
    runs = {}
    for name, report in result.reports.items():
        retimed = result.retimed if name == RUNS[0] else retime_run(report)
        runs[name] = run_trajectories(report, retimed)
    first = result.reports[RUNS[0]]
    return write_trajectories(path, runs, first.limits.names, arm=first.arm, frame=first.frame)


def run_demo(
    name: str,
    arm: Arm,
    field: TaskSpaceField,
    start_position: Any,
    start_quaternion: Any,
    *,
    event_time: float,
    push: Any,
    new_goal_position: Any,
    new_goal_quaternion: Any | None = None,
    html: str | Path | None,
    demonstrations: Sequence[np.ndarray] = (),
    table: Table | None = None,
    props: Sequence[Prop] = (),
    title: str | None = None,
    dt: float = 0.01,
    duration: float = 30.0,
    max_faces: int = 3000,
    timed: bool = True,
    live: LiveView | None = None,
) -> DemoResult:
    """Reach the start, run the three runs, retime the playback, write the HTML file (``timed``: see :func:`play`).

    ``props`` and ``title``: the scene's (:func:`write_scene`). ``live``: the task is shown in
    the live view and the runs streamed to it while they go on (:class:`robots.live_view.LiveView`).
    """
    approach = start_configuration(arm, start_position, start_quaternion, dt=dt)
    q_start = approach.q[-1]
    if live is not None:
        live.show_task(arm, title=title or f"{arm.title} playback", start=(start_position, start_quaternion),
                       goal=(field.goal_position, field.goal_quaternion), props=props, demonstrations=demonstrations,
                       table=table, max_faces=max_faces)  # fmt: skip
        live.replay(approach)
    reports = run_three(
        arm, field, q_start, event_time=event_time, push=push, new_goal_position=new_goal_position,
        new_goal_quaternion=new_goal_quaternion, dt=dt, duration=duration, timed=timed, live=live,
    )  # fmt: skip
    retimed = retime(reports["playback"].q, arm.limits)
    path = None
    size = 0
    if html is not None:
        path = write_scene(arm, reports, html, demonstrations=demonstrations, approach=approach, table=table, props=props,
                           title=title, max_faces=max_faces)  # fmt: skip
        size = path.stat().st_size
    return DemoResult(name=name, approach=approach, reports=reports, retimed=retimed, html=path, html_bytes=size)
