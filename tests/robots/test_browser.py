"""The standalone HTML file renders in headless Chromium: the robot, a pour's props (screenshots) and the page text (its DOM)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from robots.playback import reach
from robots.viewer import PlaybackScene

CHROMIUM = Path(shutil.which("chromium") or "/usr/bin/chromium")

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def screenshot(arm, tmp_path_factory) -> np.ndarray:
    if not CHROMIUM.exists():
        pytest.skip("headless Chromium is not installed at /usr/bin/chromium (apt-get install -y chromium)")
    from PIL import Image

    folder = tmp_path_factory.mktemp("browser")
    position, quaternion = arm.forward_kinematics(arm.neutral)
    report = reach(arm, position + [0.1, -0.1, -0.1], quaternion)
    scene = PlaybackScene(arm, max_faces=1500)
    scene.add_frame("goal", report.goal_position[0], report.goal_quaternion[0])
    scene.animate([report])
    page = scene.save_html(folder / "scene.html")
    image = folder / "shot.png"
    command = [
        str(CHROMIUM), "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader", "--window-size=800,600", "--virtual-time-budget=8000",
        f"--screenshot={image}", page.as_uri(),
    ]  # fmt: skip
    completed = subprocess.run(command, capture_output=True, timeout=180, cwd=folder)
    assert image.exists(), completed.stderr.decode(errors="replace")[-2000:]
    return np.asarray(Image.open(image).convert("RGB"), dtype=np.float64)


def test_screenshot_is_not_blank_or_uniform(screenshot):
    """The page shows something: the image has many distinct colours and real contrast."""
    assert screenshot.shape[:2] == (600, 800)
    assert screenshot.std(axis=(0, 1)).max() > 20.0
    assert len(np.unique(screenshot.reshape(-1, 3)[::7], axis=0)) > 200


def test_screenshot_shows_the_red_robot(screenshot):
    """Baxter's red links are drawn: a visible share of pixels is strongly red."""
    r, g, b = screenshot[..., 0], screenshot[..., 1], screenshot[..., 2]
    red = (r > 70) & (r > 2.0 * g) & (r > 2.0 * b)
    assert red.mean() > 0.01, f"only {100 * red.mean():.2f} % red pixels"


def _chromium(*arguments: str, cwd: Path) -> subprocess.CompletedProcess:
    command = [
        str(CHROMIUM), "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--enable-unsafe-swiftshader",
        "--use-angle=swiftshader", "--window-size=800,600", "--virtual-time-budget=8000", *arguments,
    ]  # fmt: skip
    return subprocess.run(command, capture_output=True, timeout=180, cwd=cwd)


@pytest.fixture(scope="module")
def pour_page(arm, tmp_path_factory) -> Path:
    """A pour scene (bottle, cup, table) with a converged run and a FAILED one, written by robots.scenarios.write_scene."""
    if not CHROMIUM.exists():
        pytest.skip("headless Chromium is not installed at /usr/bin/chromium (apt-get install -y chromium)")
    from robots.scenarios import write_scene
    from robots.scene_props import task_props
    from robots.synthetic_tasks import TASKS

    key = TASKS["pour"]
    (start_p, start_q), (goal_p, goal_q) = (arm.task_pose(key.positions[i], key.quaternions[i]) for i in (0, -1))
    approach = reach(arm, start_p, start_q)
    good = reach(arm, goal_p, goal_q, approach.q[-1])
    bad = reach(arm, goal_p + [2.0, 0.0, 0.0], goal_q, approach.q[-1], duration=1.0)  # 2 m away: it cannot converge
    props = task_props("pour", (start_p, start_q), (goal_p, goal_q))
    folder = tmp_path_factory.mktemp("pour")
    return write_scene(arm, {"playback": good, "push": bad}, folder / "pour.html", approach=approach, props=props,
                       title="pour on Baxter's right arm, method cdsp", max_faces=300)  # fmt: skip


def test_pour_screenshot_shows_the_bottle_and_the_cup(pour_page):
    """The camera is on the task: the purple bottle and the gold cup are drawn (the page text has no such colour)."""
    from PIL import Image

    image = pour_page.parent / "pour.png"
    completed = _chromium(f"--screenshot={image}", pour_page.as_uri(), cwd=pour_page.parent)
    assert image.exists(), completed.stderr.decode(errors="replace")[-2000:]
    rgb = np.asarray(Image.open(image).convert("RGB"), dtype=np.float64)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    bottle = (b > 60) & (b > 1.5 * g) & (r > 1.5 * g) & (r > 0.35 * b)  # 0x9B30FF, lit or in shadow
    cup = (r > 120) & (g > 0.6 * r) & (b < 0.45 * g)  # 0xFFD700
    assert bottle.mean() > 0.002, f"bottle: {100 * bottle.mean():.3f} % of the pixels"
    assert cup.mean() > 0.002, f"cup: {100 * cup.mean():.3f} % of the pixels"


def test_pour_page_text_shows_title_runs_and_legend(pour_page):
    """The rendered page's text (Chromium's DOM after the scripts ran) has the title, each run's status, a FAILED
    run as FAILED, and the legend."""
    import html.parser

    completed = _chromium("--dump-dom", pour_page.as_uri(), cwd=pour_page.parent)
    dom = completed.stdout.decode("utf-8", errors="replace")
    start = dom.find('<div id="cdsp-overlay">')
    assert start >= 0, completed.stderr.decode(errors="replace")[-2000:]

    class Text(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.lines, self.depth = [], 0

        def handle_starttag(self, tag, attrs):
            self.depth += tag == "div"

        def handle_endtag(self, tag):
            self.depth -= tag == "div"

        def handle_data(self, data):
            if self.depth > 0 and data.strip():
                self.lines.append(data.strip())

    parser = Text()
    parser.feed(dom[start : dom.find("<script", start)])
    text = "\n".join(parser.lines)
    assert "pour on Baxter's right arm, method cdsp" in text
    assert re.search(r"playback: converged after [\d.]+ s, final error [\d.]+ mm, [\d.]+ rad", text), text
    assert re.search(r"push: FAILED \((timeout|unreachable|singular)\) after [\d.]+ s, final error [\d.]+ mm", text), text
    for label in ("demonstrations", "reproduction", "push", "goal change"):
        assert label in text
