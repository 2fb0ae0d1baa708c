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


# The rendered notebooks (notebooks/NAME.ipynb, shown by the documentation site) are made by
# scripts/render_notebooks.py from the scripts: they must still be those scripts, executed.
RENDER = "python scripts/render_notebooks.py"


def _cells(notebook) -> list[tuple[str, str]]:
    return [(cell.cell_type, cell.source) for cell in notebook.cells]


@pytest.mark.parametrize("script", NOTEBOOKS, ids=[path.name for path in NOTEBOOKS])
def test_rendered_notebook_is_current(script: Path):
    """notebooks/NAME.ipynb has the cells of NAME.py (edit the .py, then re-render) and their outputs."""
    rendered = script.with_suffix(".ipynb")
    assert rendered.is_file(), f"{rendered.name} is missing: run {RENDER} {script.stem[:2]}"
    notebook = jupytext.read(rendered)
    assert _cells(notebook) == _cells(jupytext.read(script)), (
        f"{rendered.name} does not match {script.name}: run {RENDER} {script.stem[:2]}"
    )
    code = [cell for cell in notebook.cells if cell.cell_type == "code"]
    assert [cell.execution_count for cell in code] == list(range(1, len(code) + 1)), (
        f"{rendered.name} was not executed top to bottom: run {RENDER} {script.stem[:2]}"
    )
    outputs = [output for cell in code for output in cell.outputs]
    assert outputs, f"{rendered.name} has no outputs"
    assert not [o for o in outputs if o.output_type == "error"], f"{rendered.name} holds an error"
    if "plt." in script.read_text():
        assert any("image/png" in o.get("data", {}) for o in outputs), f"{rendered.name} has no figure"


def test_the_freshness_check_sees_an_edited_script(tmp_path: Path):
    """A changed line in the script no longer matches its rendered notebook."""
    script = NOTEBOOKS[0]
    notebook = jupytext.read(script.with_suffix(".ipynb"))
    edited = tmp_path / script.name
    edited.write_text(script.read_text().replace("\nimport ", "\nimport os  # an edit\nimport ", 1))
    assert _cells(notebook) != _cells(jupytext.read(edited))
