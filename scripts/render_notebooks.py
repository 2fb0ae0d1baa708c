"""Render the tutorials: notebooks/NAME.py (jupytext percent scripts) -> notebooks/NAME.ipynb with outputs.

    python scripts/render_notebooks.py                 # every notebook
    python scripts/render_notebooks.py 01 03           # those whose name starts with 01 or 03

Each script becomes a notebook, runs top to bottom in a fresh kernel of this interpreter
(figures inline, one BLAS thread, PYTHONHASHSEED=0, working directory a temporary folder) and
is written next to its source with its outputs. Execution timings and the kernel's path are
not recorded, so a re-render changes only what the code prints. The documentation site shows
these notebooks (mkdocs.yml); tests/test_notebooks.py fails when a .ipynb no longer matches its
.py, so edit the .py and re-run this script. Needs the test and robots extras (notebook 04
plays Baxter).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import jupytext
import nbclient
import nbformat
from ipykernel import kernelspec

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
KERNEL_NAME = "python3"
CELL_TIMEOUT = 600  # [s]


def rendered(script: Path, workdir: Path) -> nbformat.NotebookNode:
    """The notebook of ``script``, executed in ``workdir``."""
    notebook = jupytext.read(script)
    client = nbclient.NotebookClient(
        notebook, timeout=CELL_TIMEOUT, kernel_name=KERNEL_NAME, record_timing=False,
        resources={"metadata": {"path": str(workdir)}},
    )  # fmt: skip
    client.execute()
    for cell in notebook.cells:
        cell.metadata.pop("execution", None)
    return notebook


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="name prefixes of the notebooks to render (default: all)")
    args = parser.parse_args(argv)
    scripts = [p for p in sorted(NOTEBOOK_DIR.glob("*.py")) if not args.names or p.name.startswith(tuple(args.names))]
    if not scripts:
        parser.error(f"no notebooks/*.py matches {args.names}")
    with tempfile.TemporaryDirectory() as tmp:
        prefix = Path(tmp) / "jupyter"
        kernelspec.install(kernel_name=KERNEL_NAME, prefix=str(prefix))  # argv: this interpreter
        os.environ["JUPYTER_PATH"] = str(prefix / "share" / "jupyter")  # the kernel inherits the environment
        os.environ.pop("MPLBACKEND", None)  # inline figures
        os.environ.update(PYTHONHASHSEED="0", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
        for script in scripts:
            tic = time.perf_counter()
            workdir = Path(tmp) / script.stem
            workdir.mkdir()
            notebook = rendered(script, workdir)
            target = script.with_suffix(".ipynb")
            nbformat.write(notebook, target)
            print(f"{target.relative_to(NOTEBOOK_DIR.parent)}: {time.perf_counter() - tic:.0f} s, "
                  f"{target.stat().st_size / 1e3:.0f} kB", file=sys.stderr)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
