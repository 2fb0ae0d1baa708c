"""meshcat scenes: the standalone HTML file holds the robot, lines, goal frame and animation, < 20 MB."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
import umsgpack

from cdsp.exceptions import ParameterError
from robots.playback import reach
from robots.viewer import PlaybackScene, simplified_mesh

MAX_HTML_BYTES = 20 * 1024 * 1024


@pytest.fixture(scope="module")
def report(arm):
    position, quaternion = arm.forward_kinematics(arm.neutral)
    return reach(arm, position + [0.1, -0.1, -0.1], quaternion)


@pytest.fixture(scope="module")
def scene(arm, report):
    scene = PlaybackScene(arm, max_faces=1500)
    scene.add_line("reproduction", report.position)
    scene.add_frame("goal", report.goal_position[0], report.goal_quaternion[0])
    scene.animate([report, report])
    return scene


def _commands(html: str) -> list[dict]:
    blobs = re.findall(r'^"([A-Za-z0-9+/=]+)",?$', html, flags=re.MULTILINE)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def test_html_is_standalone_and_small(scene, tmp_path):
    """The file embeds meshcat's viewer script (no server, no network) and is under 20 MB."""
    path = scene.save_html(tmp_path / "out" / "scene.html")
    size = path.stat().st_size
    assert 1_000_000 < size < MAX_HTML_BYTES
    html = path.read_text()
    assert "MeshCat.Viewer" in html and "handle_command_bytearray" in html
    # Nothing is loaded from elsewhere: no external script or stylesheet.
    assert not re.search(r"<script[^>]*\bsrc=", html) and not re.search(r"<link[^>]*\bhref=", html)
    assert [p.name for p in path.parent.iterdir()] == ["scene.html"]  # no temporary left behind


def test_html_holds_robot_lines_goal_and_animation(scene):
    """The decoded commands draw every robot link, the line, the goal triad and one animation."""
    commands = _commands(scene.html())
    assert len(commands) == scene.n_commands
    objects = [c["path"] for c in commands if c["type"] == "set_object"]
    assert any("right_gripper_base_link" in p for p in objects)
    assert any("left_upper_shoulder" in p for p in objects)  # the other arm is drawn too
    assert "/meshcat/lines/reproduction" in objects and "/meshcat/frames/goal" in objects
    animations = [c for c in commands if c["type"] == "set_animation"]
    assert len(animations) == 1 and animations[0]["options"]["play"] is True
    clips = animations[0]["animations"]
    assert any("right_wrist" in clip["path"] for clip in clips)
    assert not any("torso" in clip["path"] for clip in clips)  # still links are not animated
    assert scene.animation_seconds > 2 * 1.0


def test_meshes_are_simplified_to_the_budget(arm):
    """A heavy DAE mesh (38 000 triangles) is decimated to the face budget, with unit normals."""
    from robots.viewer import visual_model

    mesh_path = next(g.meshPath for g in visual_model(arm).geometryObjects if g.name == "right_upper_shoulder_0")
    vertices, faces, normals = simplified_mesh(mesh_path, 2000)
    assert 1000 < len(faces) <= 2000
    assert faces.max() < len(vertices)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-5)


def test_bad_lines_and_options_are_refused(arm, scene):
    """A line with one point, or a silly face budget, raises ParameterError."""
    with pytest.raises(ParameterError, match="line needs"):
        scene.add_line("bad", np.zeros((1, 3)))
    with pytest.raises(ParameterError, match="max_faces"):
        PlaybackScene(arm, max_faces=10)
    with pytest.raises(ParameterError, match="at least one"):
        scene.animate([])


def test_live_viewer_listens_on_loopback_only(arm):
    """The optional live server binds 127.0.0.1 and accepts the recorded commands."""
    import shutil
    import subprocess

    from robots.viewer import live_visualizer

    visualizer, process = live_visualizer()
    try:
        assert visualizer.url().startswith("http://127.0.0.1:")
        PlaybackScene(arm, max_faces=300).send(visualizer)
        if shutil.which("ss"):
            listening = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True).stdout
            mine = [line for line in listening.splitlines() if f"pid={process.pid}," in line]
            assert mine and all("127.0.0.1:" in line for line in mine), mine
    finally:
        process.terminate()
        process.wait(timeout=10)


def test_page_text_props_and_frames_refuse_bad_input(arm, scene):
    """A page text line outside the sections (or a key with '/'), a prop of another shape, framing nothing: ParameterError."""
    from robots.scene_props import Prop

    with pytest.raises(ParameterError, match="page text goes into"):
        scene.set_text("footer", "x", "text")
    with pytest.raises(ParameterError, match="page text goes into"):
        scene.set_text("runs", "a/b", "text")
    with pytest.raises(ParameterError, match="box or a cylinder"):
        scene.add_prop(Prop("ball", "sphere", (0.1,), 0xFF00FF, np.eye(4)))
    with pytest.raises(ParameterError, match="at least one finite point"):
        scene.frame(np.full((2, 3), np.nan))


def test_flush_sends_what_was_recorded_since_and_forgets_it(arm):
    """The live view's stream: flush sends the new commands in order, once."""

    class Window:
        def __init__(self):
            self.sent = []

        def send(self, command):
            self.sent.append(command.lower())

    class Visualizer:
        window = Window()

    scene = PlaybackScene(arm, max_faces=300)
    visualizer = Visualizer()
    scene.flush(visualizer)
    first = len(visualizer.window.sent)
    assert first > 10 and scene.n_commands == 0
    scene.set_text("runs", "playback", "playback: running")
    scene.move_frame("goal", [0.6, -0.3, 0.0], [1.0, 0.0, 0.0, 0.0])
    scene.flush(visualizer)
    assert [c["type"] for c in visualizer.window.sent[first:]] == ["set_property", "set_transform"]
    assert visualizer.window.sent[first]["value"] == {"text": "playback: running", "color": "", "state": ""}
