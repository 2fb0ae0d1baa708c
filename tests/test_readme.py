"""The README's Python examples run as written (from the repository root's point of view)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(encoding="utf-8"), re.S)


def test_readme_has_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_example_runs(index, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # examples write model files to the working directory
    code = BLOCKS[index].replace('"robots/demos/data/', f'"{ROOT}/robots/demos/data/')
    exec(compile(code, f"README.md example {index}", "exec"), {"__name__": "__readme__"})
