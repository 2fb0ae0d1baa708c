"""The documentation site builds with the documented command, warnings as errors (mkdocs.yml).

Skipped (with the reason) only when the docs extra is not installed. A broken ``::: module``
reference, a docstring that documents a parameter the signature lacks, a page missing from the
nav or a dead link fails the build, and so this test.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytest.importorskip("mkdocs", reason="the docs extra is not installed: pip install -e '.[docs]'")
pytest.importorskip("mkdocstrings_handlers.python", reason="the docs extra is not installed: pip install -e '.[docs]'")
pytest.importorskip("mkdocs_jupyter", reason="the docs extra is not installed: pip install -e '.[docs]'")

BUILD_TIMEOUT = 180  # [s]; about 30 s on two cores


def _build(config: Path, site: Path, cwd: Path) -> subprocess.CompletedProcess:
    """``mkdocs build --strict`` of ``config`` into ``site``, as the README says."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT, check=False,
    )  # fmt: skip


def _small_site(tmp_path: Path, pages: dict[str, str], nav: list) -> Path:
    """mkdocs.yml's settings (theme, validation, mkdocstrings options) on a few pages of ``tmp_path``."""
    import yaml

    config = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    config.pop("hooks")  # no notebooks
    config["plugins"] = [plugin for plugin in config["plugins"] if "mkdocs-jupyter" not in plugin]
    handler = next(p for p in config["plugins"] if isinstance(p, dict) and "mkdocstrings" in p)
    python = handler["mkdocstrings"]["handlers"]["python"]
    python["paths"] = [str(ROOT)]
    python["options"]["extensions"] = [str(ROOT / e) for e in python["options"]["extensions"]]
    docs = tmp_path / "docs"
    for name, text in pages.items():
        (docs / name).parent.mkdir(parents=True, exist_ok=True)
        (docs / name).write_text(text)
    config.update(docs_dir=str(docs), nav=nav)
    path = tmp_path / "mkdocs.yml"
    path.write_text(yaml.safe_dump(config))
    return path


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    site = tmp_path_factory.mktemp("site")
    result = _build(ROOT / "mkdocs.yml", site, ROOT)
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stdout}\n{result.stderr}"
    return site


def test_the_site_builds_strictly_with_every_page(site):
    for page in ("index.html", "guide/recordings.html", "guide/robots.html", "guide/intent.html",
                 "guide/benchmarks.html", "api/cdsp.html", "api/recordings.html", "api/robots.html",
                 "design.html", "benchmarks.html"):  # fmt: skip
        assert (site / page).is_file(), page
    notebooks = sorted((ROOT / "notebooks").glob("*.py"))
    assert notebooks
    for script in notebooks:
        page = site / "notebooks" / f"{script.stem}.html"
        assert page.is_file(), page
        assert "data:image/png;base64" in page.read_text() or "plt." not in script.read_text(), f"{page}: no figure"


def test_the_api_reference_shows_the_docstrings(site):
    api = (site / "api" / "cdsp.html").read_text()
    for name in ("fit_orientation", "fit_pose", "Learn a position primitive from demonstrations that share a goal"):
        assert name in api
    assert ":class:" not in api and ":func:" not in api  # Sphinx roles rendered as code
    recordings = (site / "api" / "recordings.html").read_text()
    assert "UniformClock" in recordings and "Preprocessing" in recordings


def test_the_build_settings_pass_a_good_page(tmp_path):
    config = _small_site(tmp_path, {"index.md": "# Home\n\n::: cdsp.io.load\n"}, ["index.md"])
    result = _build(config, tmp_path / "site", tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_build_settings_fail_on_a_broken_reference_a_missing_page_a_dead_link_or_an_orphan(tmp_path):
    pages = {
        "index.md": "# Home\n\nSee [the guide](guide/gone.md).\n",  # a dead link
        "orphan.md": "# Not in the nav\n",
        "api.md": "# API\n\n::: cdsp.no_such_module\n",  # a broken reference
    }
    config = _small_site(tmp_path, pages, ["index.md", {"Guide": "guide/missing.md"}, "api.md"])
    result = _build(config, tmp_path / "site", tmp_path)
    output = result.stdout + result.stderr
    assert result.returncode != 0, output
    for named in ("guide/gone.md", "orphan.md", "guide/missing.md", "cdsp.no_such_module"):
        assert named in output, (named, output)
