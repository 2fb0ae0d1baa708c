"""MkDocs hooks of the documentation site (mkdocs.yml).

- The tutorials live in notebooks/ beside their jupytext sources, not in docs/: every
  notebooks/*.ipynb joins the site's files as ``notebooks/NAME.ipynb`` (mkdocs-jupyter renders
  them), before the other plugins see the files.
- The guides link to repository files that are no page of the site (``../README.md``,
  ``../benchmarks/README.md``, source files): such a link, when its target exists, is shown as
  the file's repository path instead. A link to a file that does not exist is left alone, so
  that the strict build fails on it.
"""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
_LINK = re.compile(r"(?<!!)\[([^\]\n]+)\]\(([^)\s]+)\)")


@event_priority(100)  # before mkdocs-jupyter turns .ipynb files into pages
def on_files(files: Files, config) -> Files:
    for notebook in sorted((ROOT / "notebooks").glob("*.ipynb")):
        files.append(File(f"notebooks/{notebook.name}", str(ROOT), config["site_dir"], config["use_directory_urls"]))
    return files


def on_page_markdown(markdown: str, page, config, files: Files) -> str:
    if page.file.abs_src_path is None or not page.file.src_uri.endswith(".md"):
        return markdown
    here = Path(page.file.abs_src_path).parent
    docs = Path(config["docs_dir"]).resolve()

    def replace(match: re.Match) -> str:
        text, target = match.groups()
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith(("#", "/")):
            return match.group(0)
        path = (here / target.split("#", 1)[0]).resolve()
        if path.is_relative_to(docs) or not path.is_relative_to(ROOT) or not path.exists():
            return match.group(0)
        if files.get_file_from_path(path.relative_to(ROOT).as_posix()) is not None:
            return match.group(0)  # a file the site has (a notebook)
        where = path.relative_to(ROOT).as_posix()
        return f"{text} (`{where}` in the repository)" if where not in text else f"{text} (in the repository)"

    return _LINK.sub(replace, markdown)
