"""--live: the runs stream to a meshcat server on 127.0.0.1 while they are simulated; the server stops with the command.

Headless: a websocket client (tornado, which meshcat's server runs on) stands in for the browser.
"""

from __future__ import annotations

import asyncio
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import tornado.websocket
import umsgpack

from cdsp.cli import main
from cdsp.exceptions import ParameterError
from robots.fields import PointAttractor
from robots.live_view import LiveView
from robots.playback import play

ROOT = Path(__file__).resolve().parents[2]
#: A quick demo: --fast fit, no HTML file.
DEMO = [sys.executable, "-m", "cdsp.cli", "demo", "pick_and_place", "--fast", "--no-html", "--live"]


class Client:
    """A websocket client of a meshcat server in a thread: every message, decoded, with its arrival time."""

    def __init__(self, url: str) -> None:
        parts = urllib.parse.urlsplit(url)
        self.address = f"ws://{parts.netloc}/"
        self.messages: list[tuple[float, dict]] = []
        self.connected = threading.Event()
        self.thread = threading.Thread(target=lambda: asyncio.run(self._collect()), daemon=True)
        self.thread.start()
        assert self.connected.wait(10), "the websocket did not connect"

    async def _collect(self) -> None:
        connection = await tornado.websocket.websocket_connect(self.address)
        self.connected.set()
        while (message := await connection.read_message()) is not None:  # None: the server closed
            self.messages.append((time.monotonic(), umsgpack.unpackb(message)))

    def texts(self, section: str) -> list[tuple[float, str, str]]:
        """``(time, key, text)`` of the page text lines of a section, in arrival order."""
        prefix = f"/cdsp/overlay/{section}/"
        return [(t, m["path"][len(prefix) :], m["value"]["text"]) for t, m in self.messages
                if m["type"] == "set_property" and m["path"].startswith(prefix)]  # fmt: skip

    def transforms(self, name: str) -> list[float]:
        return [t for t, m in self.messages if m["type"] == "set_transform" and name in m["path"]]


def _start(command: list[str]) -> tuple[subprocess.Popen, str, list[str]]:
    """Start the command; returns it, the live view's URL from its stderr and the lines read."""
    # A shell without job control starts background commands with SIGINT ignored, and children inherit
    # that (then Python installs no KeyboardInterrupt handler): give the command the default, as a terminal does.
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # fmt: skip
    lines = []
    while (line := process.stderr.readline()) != "":
        lines.append(line)
        if (found := re.search(r"live view: (http://\S+)", line)) is not None:
            return process, found.group(1), lines
    process.wait(timeout=60)
    pytest.fail("no live view URL on stderr: " + "".join(lines))


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry))
    return out


def _refused(url: str) -> bool:
    try:
        urllib.request.urlopen(url, timeout=2)
    except (urllib.error.URLError, ConnectionError):
        return True
    return False


pytestmark = pytest.mark.skipif(not Path("/proc").is_dir(), reason="finds the server process through /proc")


def test_live_demo_streams_while_it_runs_and_stops_its_server():
    """--live: the URL is on 127.0.0.1 and answers HTTP with the page; transforms and each run's clock arrive over
    the runs (not in one burst), each run's status when it ends; the server is gone after the command."""
    process, url, _ = _start([*DEMO, "--live-speed", "4"])
    try:
        parts = urllib.parse.urlsplit(url)
        assert parts.hostname == "127.0.0.1" and parts.port
        page = urllib.request.urlopen(url, timeout=10).read().decode()
        assert 'id="cdsp-overlay"' in page and "main.min.js" in page
        servers = _children(process.pid)
        assert servers, "no server process"
        client = Client(url)
        out, err = process.communicate(timeout=240)
    finally:
        process.kill()
    assert process.returncode == 0, out + err
    client.thread.join(10)
    wrist = client.transforms("right_wrist")
    assert len(wrist) > 50 and wrist[-1] - wrist[0] > 2.0, (len(wrist), wrist[-1] - wrist[0] if wrist else None)
    runs = client.texts("runs")
    for name in ("playback", "push", "goal_change"):
        running = [t for t, key, text in runs if key == name and "running" in text]
        final = [(t, text) for t, key, text in runs if key == name and "running" not in text]
        assert len(running) > 5 and final and final[-1][0] >= running[-1], name
        assert "converged" in final[-1][1] and "final error" in final[-1][1]
    assert "pick_and_place on Baxter's right arm" in client.texts("title")[-1][2]
    assert _refused(url) and not [pid for pid in servers if Path(f"/proc/{pid}").exists()]


def test_ctrl_c_ends_the_live_demo_cleanly():
    """SIGINT during a run: exit 130, one line, no traceback, and the server is gone."""
    process, url, _ = _start(DEMO)
    try:
        servers = _children(process.pid)
        client = Client(url)
        deadline = time.monotonic() + 120
        while not any(key == "playback" for _, key, _ in client.texts("runs")) and time.monotonic() < deadline:
            time.sleep(0.1)  # until the first run streams
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=30)
    finally:
        process.kill()
    assert process.returncode == 130, out + err
    assert "Traceback" not in err and err.strip().endswith("cdsp demo: interrupted")
    assert _refused(url) and servers and not [pid for pid in servers if Path(f"/proc/{pid}").exists()]


def test_play_streams_every_tick_batch_before_the_run_returns(arm):
    """In process: the transforms of a run reach the browser while play() is still running (not a replay after it)."""
    position, quaternion = arm.forward_kinematics(arm.neutral)
    goal = position + np.array([0.05, -0.1, -0.1])
    with LiveView(speed=5.0) as live:
        client = Client(live.url)
        live.show_task(arm, title="a reach", start=(position, quaternion), goal=(goal, quaternion), max_faces=300)
        live.begin_run("playback")
        report = play(arm, PointAttractor(goal, quaternion), on_tick=live.tick)
        returned = time.monotonic()
        live.end_run("playback", report)
        deadline = time.monotonic() + 30.0  # the last messages reach the client through the server: wait for them, not a fixed time
        while time.monotonic() < deadline and not any(text.startswith("playback: converged") for _, _, text in client.texts("runs")):
            time.sleep(0.05)
    assert report.converged and report.duration > 1.0
    wrist = client.transforms("right_wrist")
    before = [t for t in wrist if t < returned]
    # speed 5: the run takes duration / 5 s of wall time, frames all along it
    assert len(before) >= 5 and returned - before[0] > 0.5 * report.duration / 5.0
    assert client.texts("runs")[-1][2].startswith("playback: converged")
    assert live.process.poll() is not None


def test_live_speed_without_live_or_out_of_range_is_one_line_exit_2(capsys):
    """--live-speed needs --live and 0.1-10: one line, exit 2, before any work."""
    assert main(["demo", "draw", "--no-html", "--live-speed", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--live-speed 2: it sets the pace of the live view; add --live" in err
    assert main(["play", "missing.json", "--live", "--live-speed", "50"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected 0.1 to 10" in err
    with pytest.raises(ParameterError, match="speed must be within"):
        LiveView(speed=0.0)


def test_bad_options_with_live_are_one_line_before_the_server_starts(capsys, tmp_path):
    """--live with another bad option: the usual one-line error (exit 2), no live view URL, no server started."""
    assert main(["play", "missing.json", "--live", "--event-time", "50", "--duration", "10"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "live view:" not in err and "--event-time 50 s is not before --duration" in err
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    assert main(["demo", "pour", "--live", "--out", str(a_file)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "live view:" not in err and "--out" in err


def test_a_live_view_that_fails_to_start_stops_its_server(monkeypatch):
    """The server is started first: when what follows fails (the first message), the server is stopped, not left running."""
    import robots.live_view

    original, started = robots.live_view.live_visualizer, []

    def recording_visualizer(*args, **kwargs):
        visualizer, process = original(*args, **kwargs)
        started.append(process)
        return visualizer, process

    def refused(visualizer, command):
        raise ParameterError("the server refused the message")

    monkeypatch.setattr(robots.live_view, "live_visualizer", recording_visualizer)
    monkeypatch.setattr(robots.live_view, "send_command", refused)
    try:
        with pytest.raises(ParameterError, match="refused"):
            LiveView()
        assert started and started[0].poll() is not None
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
                process.wait()
