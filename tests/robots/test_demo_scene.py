"""robots.demo_scene: the task, the runs and their text in a demo's scene (HTML file and live view alike)."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest
import umsgpack

from cdsp.spaces import quaternion as quat
from robots.demo_scene import (
    LEGEND,
    RUN_COLORS,
    add_run,
    add_task,
    run_status,
    scene_options,
    title_text,
)
from robots.playback import reach
from robots.scenarios import write_scene
from robots.scene_page import OVERLAY_PATH
from robots.scene_props import task_props
from robots.synthetic_tasks import TASKS
from robots.viewer import COLORS, PlaybackScene


def _commands(html: str) -> list[dict]:
    blobs = re.findall(r'^"([A-Za-z0-9+/=]+)",?$', html, flags=re.MULTILINE)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.fixture(scope="module")
def pour_poses(arm):
    key = TASKS["pour"]
    return arm.task_pose(key.positions[0], key.quaternions[0]), arm.task_pose(key.positions[-1], key.quaternions[-1])


@pytest.fixture(scope="module")
def runs(arm, pour_poses):
    """A converged run from the pour's start to its goal, and one that cannot reach a goal 2 m away."""
    (start_p, start_q), (goal_p, goal_q) = pour_poses
    at_start = reach(arm, start_p, start_q)
    good = reach(arm, goal_p, goal_q, at_start.q[-1])
    bad = reach(arm, goal_p + [2.0, 0.0, 0.0], goal_q, at_start.q[-1], duration=1.0)
    assert good.converged and not bad.converged
    return at_start, good, bad


def _texts(commands):
    """``{(section, key): value}`` of the page text commands, the last of each."""
    out = {}
    for c in commands:
        if c["type"] == "set_property" and c["path"].startswith(OVERLAY_PATH + "/"):
            section, key = c["path"][len(OVERLAY_PATH) + 1 :].split("/")
            out[section, key] = c["value"]
    return out


def test_title_and_status_lines(runs):
    """The title names task, arm and method; a run's line says converged or FAILED (why) with its final errors."""
    _, good, bad = runs
    assert title_text("pour", "Baxter's right arm", "cdsp") == "pour on Baxter's right arm, method cdsp"
    text, failed = run_status("playback", good)
    assert not failed and text.startswith("playback: converged after ")
    assert f"final error {1e3 * good.final_position_error:.2f} mm, {good.final_orientation_error:.4f} rad" in text
    text, failed = run_status("goal_change", bad)
    assert failed and text.startswith(f"goal change: FAILED ({bad.status})")


def test_the_task_scene_holds_props_title_legend_and_a_framed_camera(arm, pour_poses):
    """add_task draws the props, writes the title and the legend (the COLORS), and aims the camera at the
    task: every prop corner, the start and the goal are inside the 75 degree view, not the default camera."""
    start, goal = pour_poses
    props = task_props("pour", start, goal)
    scene = PlaybackScene(arm, max_faces=300)
    add_task(scene, title="pour on Baxter's right arm, method cdsp", start=start, goal=goal, props=props)
    commands = _commands(scene.html())
    objects = {c["path"] for c in commands if c["type"] == "set_object"}
    assert {"/meshcat/props/bottle/shape", "/meshcat/props/cup/shape", "/meshcat/props/table/shape"} <= objects
    texts = _texts(commands)
    assert texts["title", "task"]["text"] == "pour on Baxter's right arm, method cdsp"
    legend = {value["text"]: value["color"] for (section, _), value in texts.items() if section == "legend"}
    assert legend == {label: f"#{color:06x}" for label, color in LEGEND}
    assert set(legend.values()) == {f"#{c:06x}" for c in COLORS.values()}
    shift = [c for c in commands if c["type"] == "set_transform" and c["path"] == "/meshcat"][-1]
    shift = np.array(shift["matrix"]).reshape(4, 4).T  # column-major
    camera = [c for c in commands if c["type"] == "set_property" and c["path"] == "/Cameras/default/rotated/<object>"][-1]
    x, z, minus_y = camera["value"]  # meshcat's y-up camera frame
    eye = np.array([x, -minus_y, z])
    assert not np.allclose(eye, arm.description.camera)
    points = np.vstack([p.corners() for p in props] + [start[0], goal[0]]) + shift[:3, 3]
    angles = np.degrees(np.arccos([(p - eye) @ -eye / np.linalg.norm(p - eye) / np.linalg.norm(eye) for p in points]))
    assert angles.max() < 37.5, angles.max()


def test_a_run_adds_its_path_and_status(arm, runs):
    """add_run draws the run's path in its colour and its status; a failed run's line says FAILED, styled."""
    _, good, bad = runs
    scene = PlaybackScene(arm, max_faces=300)
    add_run(scene, "playback", good)
    add_run(scene, "push", bad)
    commands = _commands(scene.html())
    lines = {c["path"]: c for c in commands if c["type"] == "set_object" and "/lines/" in c["path"]}
    assert set(lines) == {"/meshcat/lines/reproduction_playback", "/meshcat/lines/reproduction_push"}
    assert lines["/meshcat/lines/reproduction_push"]["object"]["materials"][0]["color"] == RUN_COLORS["push"]
    texts = _texts(commands)
    assert texts["runs", "playback"]["state"] == "" and "converged" in texts["runs", "playback"]["text"]
    assert texts["runs", "push"]["state"] == "failed" and texts["runs", "push"]["text"].startswith("push: FAILED")


def test_the_html_file_holds_the_runs_text_and_carried_props(arm, runs, pour_poses, tmp_path):
    """write_scene: title, each run's status, the legend, and the bottle animated with the gripper after the approach."""
    at_start, good, bad = runs
    props = task_props("pour", *pour_poses)
    path = write_scene(arm, {"playback": good, "push": bad}, tmp_path / "pour.html", approach=at_start, props=props,
                       title="pour on Baxter's right arm, method cdsp", max_faces=300)  # fmt: skip
    html = path.read_text()
    assert "<title>cdsp: pour on Baxter&#x27;s right arm, method cdsp</title>" in html
    commands = _commands(html)
    texts = _texts(commands)
    assert "FAILED" in texts["runs", "push"]["text"] and "converged" in texts["runs", "playback"]["text"]
    clips = next(c for c in commands if c["type"] == "set_animation")["animations"]
    bottle = next(clip for clip in clips if clip["path"] == "/meshcat/props/bottle")["clip"]["tracks"][0]["keys"]
    np.testing.assert_allclose(bottle[0]["value"], props[0].pose[:3, 3], atol=1e-6)  # waits at the start
    gripper = np.eye(4)
    gripper[:3, :3], gripper[:3, 3] = quat.to_matrix(bad.quaternion[-1]), bad.position[-1]
    np.testing.assert_allclose(bottle[-1]["value"], (gripper @ props[0].grip)[:3, 3], atol=1e-6)  # carried


def test_scene_options_pick_props_by_name(arm, pour_poses):
    """A recording's name chooses the props (bottle2shelf: a shelf), placed at the start and the goal; no poses, no props."""
    options = scene_options(arm, task="pick_and_place", method="cdsp", names=("bottle2shelf", "pick_and_place"),
                            start=pour_poses[0], goal=pour_poses[1])  # fmt: skip
    assert {p.name for p in options["props"]} >= {"bottle", "shelf", "table"}
    assert options["title"] == "pick_and_place on Baxter's right arm, method cdsp" and options["live"] is None
    assert scene_options(arm, task="draw Sshape", method="cdsp")["props"] == []


def test_the_default_page_title_is_the_scenes(tmp_path):
    """Without a title, write_scene's page is titled as PlaybackScene's (``cdsp: Franka Panda playback``, no "the")."""
    from robots.arm import load_arm

    panda = load_arm("panda")
    position, quaternion = panda.forward_kinematics(panda.neutral)
    run = reach(panda, position + [0.0, 0.0, -0.02], quaternion, panda.neutral)
    html = write_scene(panda, {"playback": run}, tmp_path / "panda.html", max_faces=300).read_text()
    assert "<title>cdsp: Franka Panda playback</title>" in html
