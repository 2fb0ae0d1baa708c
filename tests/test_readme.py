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


#: The README's `cdsp demo ... --data ../shared/...` commands: real recordings, run as written.
REAL_DATA_DEMOS = re.findall(r"`(cdsp demo \w+ --data \.\./shared/[^`]+)`", (ROOT / "README.md").read_text(encoding="utf-8"))


def test_readme_has_a_real_data_demo():
    assert REAL_DATA_DEMOS


@pytest.mark.parametrize("command", REAL_DATA_DEMOS)
def test_readme_real_data_demo_runs(command, tmp_path, monkeypatch):
    """The command exits 0 (every run converged within the limits), from the repository root."""
    from cdsp.cli import main

    argv = command.split()[1:]
    data = ROOT / argv[argv.index("--data") + 1]
    if not data.exists():
        pytest.skip(f"{data} is not here (the shared data folder is only on developer and CI machines)")
    monkeypatch.chdir(ROOT)
    assert main([*argv, "--no-html", "--out", str(tmp_path)]) == 0
