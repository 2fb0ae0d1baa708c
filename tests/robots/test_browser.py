"""The standalone HTML file renders the robot in headless Chromium (a screenshot check)."""

from __future__ import annotations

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
