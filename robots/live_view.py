"""The live view (``--live``): the runs streamed to a meshcat server on 127.0.0.1 while the simulation runs.

A :class:`LiveView` starts the loopback meshcat server of :func:`robots.viewer.live_visualizer`
with the scene's page (:func:`robots.scene_page.live_page`: meshcat's viewer and the page
text) before anything else, so that its URL is printed while the primitive is learned. Then
the robot and the task (:meth:`LiveView.show_task`: the same props, lines, title, legend and
camera as the HTML file, :mod:`robots.demo_scene`), the move to the start
(:meth:`LiveView.replay`), and each run as it is computed: :func:`robots.playback.play` calls :meth:`LiveView.tick` at every control tick,
which sends the links, the carried props, the goal frame, the gripper's path so far and the
run's clock at ``fps`` frames per second, and holds the simulation to ``speed`` times real
time, so that the arm moves in the browser as it would on the robot. When a run
ends, :meth:`LiveView.end_run` shows its status. The server's tree keeps the scene: a browser
that opens the page late sees the current state, and the page keeps the last one after the
server has stopped.

:meth:`LiveView.close` (or leaving the ``with`` block, also on Ctrl-C) stops the server and
waits for it; the server stops by itself if this process is killed.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError
from robots.arm import Arm
from robots.demo_scene import RUN_COLORS, Table, add_run, add_task, run_label
from robots.playback import PlaybackReport
from robots.scene_page import live_page
from robots.scene_props import Prop
from robots.viewer import PlaybackScene, live_visualizer, send_command, text_command

#: Slowest and fastest ``speed`` (times real time).
SPEEDS = (0.1, 10.0)


class LiveView:
    """A live meshcat view of an arm's runs (see the module docstring).

    Args:
        speed: simulated seconds per wall-clock second (1: real time), within :data:`SPEEDS`.
        fps: frames sent per wall-clock second.
        timeout: [s] for the server to start.

    Raises:
        ParameterError: a speed out of range, or the server did not start.
    """

    def __init__(self, *, speed: float = 1.0, fps: int = 25, timeout: float = 20.0) -> None:
        if not SPEEDS[0] <= speed <= SPEEDS[1] or fps < 1:
            raise ParameterError(
                f"the live view's speed must be within {SPEEDS[0]:g}-{SPEEDS[1]:g}, fps >= 1, got {speed}, {fps}"
            )
        self._speed = float(speed)
        self._period = self._speed / fps  # simulated seconds between frames: fps frames per wall-clock second
        self._visualizer, self._process = live_visualizer(timeout, page=live_page("cdsp live view"))
        self._scene: PlaybackScene | None = None
        self._arm: Arm | None = None
        self._run: str | None = None
        self._path: list[np.ndarray] = []
        self._next_frame = 0.0
        self._clock: float | None = None  # wall time of the current run's t = 0
        waiting = text_command("title", "task", "cdsp live view: waiting for the runs (the primitive is being learned or loaded)")
        try:
            send_command(self._visualizer, waiting)
        except BaseException:  # no `with` block to leave yet: stop the server here
            self.close()
            raise

    @property
    def url(self) -> str:
        """The page to open in a browser on this machine (``http://127.0.0.1:PORT/static/``)."""
        return str(self._visualizer.url())

    @property
    def process(self) -> subprocess.Popen:
        """The server process."""
        return self._process

    @property
    def speed(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self._speed

    def _send(self) -> None:
        self._scene.flush(self._visualizer)

    def show_task(
        self,
        arm: Arm,
        *,
        title: str,
        start: tuple[Any, Any],
        goal: tuple[Any, Any],
        props: Sequence[Prop] = (),
        demonstrations: Sequence[np.ndarray] = (),
        table: Table | None = None,
        max_faces: int = 3000,
    ) -> None:
        """The robot and the task before the runs (:func:`robots.demo_scene.add_task`)."""
        self._arm = arm
        self._scene = PlaybackScene(arm, max_faces=max_faces)
        add_task(self._scene, title=title, start=start, goal=goal, props=props, demonstrations=demonstrations, table=table)
        self._send()

    def _frame(self, t: float, q: np.ndarray, goal_position: Any, goal_quaternion: Any, *, carried: bool) -> None:
        """One frame at simulated time ``t`` [s] of the current run, held to ``speed`` times real time."""
        scene = self._scene
        for path, matrix in scene.link_transforms(q):
            scene.set_transform(path, matrix)
        position, quaternion = self._arm.forward_kinematics(q)
        if carried:
            for path, matrix in scene.carried_transforms(position, quaternion):
                scene.set_transform(path, matrix)
        scene.move_frame("goal", goal_position, goal_quaternion)
        if self._run is not None:
            self._path.append(position)
            if len(self._path) > 1:
                scene.add_line(f"reproduction_{self._run}", np.array(self._path), color=RUN_COLORS[self._run], width=3.0)
            scene.set_text("runs", self._run, f"{run_label(self._run)}: running, t = {t:.2f} s", color=RUN_COLORS[self._run],
                           state="running")  # fmt: skip
        self._send()
        now = time.perf_counter()
        if self._clock is None:
            self._clock = now - t / self._speed
        wait = self._clock + t / self._speed - now
        if wait > 0:
            time.sleep(wait)

    def replay(self, report: PlaybackReport) -> None:
        """Play a report already computed (the move to the start pose) at ``speed``; carried props wait at their start."""
        self._run, self._clock = None, None
        stride = max(1, int(round(self._period / report.dt)))
        for row in [*range(0, len(report.t), stride), len(report.t) - 1]:
            goal = report.goal_position[row], report.goal_quaternion[row]
            self._frame(float(report.t[row]), report.q[row], *goal, carried=False)

    def begin_run(self, name: str) -> None:
        """A run starts (one of :data:`robots.scenarios.RUNS`): its path and clock start over."""
        if name not in RUN_COLORS:
            raise ParameterError(f"unknown run {name!r}; the runs are {', '.join(RUN_COLORS)}")
        self._run, self._path, self._next_frame, self._clock = name, [], 0.0, None

    def tick(self, t: float, q: np.ndarray, goal_position: np.ndarray, goal_quaternion: np.ndarray) -> None:
        """A control tick of the current run (:func:`robots.playback.play`'s ``on_tick``): a frame every ``speed / fps`` s."""
        if t + 1e-9 >= self._next_frame:
            self._next_frame = t + self._period
            self._frame(t, q, goal_position, goal_quaternion, carried=True)

    def end_run(self, name: str, report: PlaybackReport) -> None:
        """The run has ended: the arm where it stopped, its whole path and its status line (:func:`robots.demo_scene.add_run`)."""
        for path, matrix in self._scene.link_transforms(report.q[-1]):
            self._scene.set_transform(path, matrix)
        add_run(self._scene, name, report)
        self._send()
        self._run = None

    def close(self) -> None:
        """Stop the server and wait for it (idempotent)."""
        try:
            self._visualizer.window.zmq_socket.close(linger=0)  # a request cut short by Ctrl-C must not block the exit
        finally:
            if self._process.poll() is None:
                self._process.terminate()
                try:
                    self._process.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._process.kill()
                    self._process.wait()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
