"""Every tutorial in notebooks/ (jupytext percent scripts) runs from top to bottom as a notebook."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")
nbclient = pytest.importorskip("nbclient")
ipykernel_kernelspec = pytest.importorskip("ipykernel.kernelspec")
from nbclient.exceptions import CellExecutionError  # noqa: E402 - after the importorskip

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.py"))
KERNEL_NAME = "python3"
CELL_TIMEOUT = 300  # [s] per cell


@pytest.fixture(scope="module")
def kernel_path(tmp_path_factory) -> Path:
    """A python3 kernelspec that runs this interpreter, installed into a temporary prefix."""
    prefix = tmp_path_factory.mktemp("jupyter_prefix")
    # install() writes argv = [sys.executable, "-m", "ipykernel_launcher", ...].
    ipykernel_kernelspec.install(kernel_name=KERNEL_NAME, prefix=str(prefix))
    kernel_json = prefix / "share" / "jupyter" / "kernels" / KERNEL_NAME / "kernel.json"
    assert sys.executable in kernel_json.read_text(encoding="utf-8")
    return prefix / "share" / "jupyter"


def test_notebooks_found():
    """The notebooks folder holds at least one jupytext script (else the runner tests nothing)."""
    assert NOTEBOOKS, f"no notebooks/*.py in {NOTEBOOK_DIR}"


@pytest.mark.parametrize("script", NOTEBOOKS, ids=[path.name for path in NOTEBOOKS])
def test_notebook_executes(script: Path, tmp_path: Path, kernel_path: Path, monkeypatch):
    """The notebook made from a jupytext script executes every cell without an error."""
    # The kernel inherits this environment: our kernelspec first (JUPYTER_PATH wins over the
    # user's and the system's kernelspecs) and a non-interactive matplotlib backend.
    monkeypatch.setenv("JUPYTER_PATH", str(kernel_path))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    notebook = jupytext.read(script)
    client = nbclient.NotebookClient(
        notebook,
        timeout=CELL_TIMEOUT,
        kernel_name=KERNEL_NAME,
        resources={"metadata": {"path": str(tmp_path)}},  # the kernel's working directory
    )
    executed = tmp_path / script.with_suffix(".ipynb").name
    try:
        client.execute()
    except CellExecutionError as exc:
        # exc holds the failing cell's source and traceback; add what the cell printed.
        pytest.fail(
            f"{script.name} failed (executed notebook: {executed}):\n{_printed_by_failing_cell(notebook)}{exc}",
            pytrace=False,
        )
    finally:
        executed.write_text(jupytext.writes(notebook, fmt="ipynb"), encoding="utf-8")


def _printed_by_failing_cell(notebook) -> str:
    """The stdout/stderr of the cell that raised, or "" if there is none."""
    for cell in notebook.cells:
        outputs = cell.get("outputs", [])
        if any(output.get("output_type") == "error" for output in outputs):
            printed = "".join(o.get("text", "") for o in outputs if o.get("output_type") == "stream")
            return f"--- output of the failing cell ---\n{printed}\n" if printed else ""
    return ""
