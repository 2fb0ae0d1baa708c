"""Every tutorial in notebooks/ (jupytext percent scripts) runs from top to bottom as a notebook."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")
nbclient = pytest.importorskip("nbclient")
ipykernel_kernelspec = pytest.importorskip("ipykernel.kernelspec")
from jupyter_client.kernelspec import KernelSpecManager  # noqa: E402 - after the importorskips
from nbclient.exceptions import CellExecutionError  # noqa: E402

NOTEBOOK_DIR = Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.py"))
KERNEL_NAME = "python3"
CELL_TIMEOUT = 300  # [s] per cell
_ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*m")  # colours in IPython tracebacks


@pytest.fixture(scope="module")
def kernel_path(tmp_path_factory) -> Path:
    """A python3 kernelspec that runs this interpreter, installed into a temporary prefix."""
    prefix = tmp_path_factory.mktemp("jupyter_prefix")
    path = prefix / "share" / "jupyter"
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("JUPYTER_PATH", str(path))
        # install() writes argv = [sys.executable, "-m", "ipykernel_launcher", ...].
        ipykernel_kernelspec.install(kernel_name=KERNEL_NAME, prefix=str(prefix))
        spec = KernelSpecManager().get_kernel_spec(KERNEL_NAME)
    assert Path(spec.resource_dir).parent.parent == path, spec.resource_dir
    assert spec.argv[0] == sys.executable, spec.argv
    return path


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
    failure = None
    try:
        client.execute()
    except CellExecutionError as exc:
        failure = _ANSI_ESCAPE.sub("", str(exc))  # the failing cell's source, output, traceback
    finally:
        executed.write_text(jupytext.writes(notebook, fmt="ipynb"), encoding="utf-8")
    if failure is not None:
        pytest.fail(f"{script.name} failed (executed notebook: {executed}):\n{failure}", pytrace=False)
