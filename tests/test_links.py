"""Links in the documentation resolve inside the repository, and nothing refers to a file outside it.

- Every Markdown link and image in README.md, benchmarks/README.md and docs/**/*.md points to a
  file or folder of the repository that exists, and a ``#fragment`` to a heading of the target
  (GitHub-style slugs). A link under docs/notebooks/ is a rendered tutorial, which the site's
  hook (scripts/mkdocs_hooks.py) takes from notebooks/. http(s) links are checked for their
  form only: the tests use no network.
- Every mention of ``docs/NAME.md`` or ``docs/NAME.md#fragment`` in the project's text files
  (code, docstrings, comments, Markdown, TOML) names a page and a heading that exist.
- No project text file refers to the design notes, the peers' anchors or the seed text that
  lived outside the repository (the forbidden names are assembled below, so that this file does
  not match them itself). Data paths a user passes on the command line (``--data
  ../shared/data/...``) are data, not documentation, and stay allowed.

The checker itself is tested on a small tree in ``tmp_path``: it must flag a dead link.
"""

from __future__ import annotations

import re
import subprocess
import unicodedata
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Names of the notes that lived beside the repository, never inside it.
FORBIDDEN = ("DESIGN" + ".md", "ANCHORS" + ".md", "shared" + "/seed")
#: Text files scanned for forbidden names and for docs/ references.
TEXT_SUFFIXES = (".py", ".md", ".toml")
#: Folders never scanned (environments, build output, benchmark output).
SKIPPED_PARTS = {".git", ".venv", "venv", "env", "__pycache__", "build", "dist", "site", ".pytest_cache"}

_FENCE = re.compile(r"^\s*(```|~~~)")
_HEADING = re.compile(r"^\s{0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
_INLINE_CODE = re.compile(r"(`+)(.+?)\1")
_LINK = re.compile(r"!?\[((?:[^\[\]]|\[[^\]]*\])*)\]\(\s*(<[^>]*>|[^()\s]*(?:\([^()\s]*\)[^()\s]*)*)(?:\s+[\"'(][^)]*)?\s*\)")
_REFERENCE_DEFINITION = re.compile(r"^\s{0,3}\[([^\]]+)\]:\s*(\S+)")
_DOCS_MENTION = re.compile(r"(?<![\w./-])docs/([\w./-]+?\.md)(#[\w-]+)?")
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: inline markup dropped, lower case, punctuation removed, spaces to '-'."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images: their text
    text = re.sub(r"<[^>]+>", "", text)  # inline HTML
    text = text.replace("`", "")
    text = unicodedata.normalize("NFC", text).strip().lower()
    text = "".join(ch for ch in text if ch.isalnum() or ch in " -_")
    return text.replace(" ", "-")


def _outside_fences(text: str) -> list[tuple[int, str]]:
    """(line number, line) of the lines that are not inside a fenced code block."""
    out, fenced = [], False
    for number, line in enumerate(text.splitlines(), start=1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            out.append((number, line))
    return out


def heading_anchors(path: Path) -> set[str]:
    """The anchors of a Markdown file's headings, with GitHub's -1, -2, ... for repeated ones."""
    anchors: set[str] = set()
    seen: dict[str, int] = {}
    for _, line in _outside_fences(path.read_text(encoding="utf-8")):
        match = _HEADING.match(line)
        if not match:
            continue
        slug = github_slug(match.group(2))
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        anchors.add(slug if count == 0 else f"{slug}-{count}")
    return anchors


def markdown_links(path: Path) -> list[tuple[int, str]]:
    """(line number, target) of every inline link, image and reference definition outside code."""
    links = []
    for number, line in _outside_fences(path.read_text(encoding="utf-8")):
        line = _INLINE_CODE.sub("", line)
        definition = _REFERENCE_DEFINITION.match(line)
        if definition:
            links.append((number, definition.group(2)))
            continue
        for match in _LINK.finditer(line):
            links.append((number, match.group(2).strip("<>")))
    return links


def _resolve(source: Path, target_path: str, root: Path) -> Path:
    path = (source.parent / unquote(target_path)).resolve()
    docs_notebooks = (root / "docs" / "notebooks").resolve()
    if path.is_relative_to(docs_notebooks):  # the site takes the rendered tutorials from notebooks/
        path = (root / "notebooks" / path.relative_to(docs_notebooks)).resolve()
    return path


def link_problems(source: Path, target: str, root: Path) -> str | None:
    """What is wrong with one link target of a Markdown file (None: it resolves)."""
    if _SCHEME.match(target):
        parts = urlsplit(target)
        if parts.scheme in ("http", "https"):
            if "." not in parts.netloc or " " in target:
                return f"malformed web link {target!r}"
            return None
        return f"link with an unexpected scheme {target!r}"
    path_part, _, fragment = target.partition("#")
    path = _resolve(source, path_part, root) if path_part else source.resolve()
    if not path.is_relative_to(root.resolve()):
        return f"{target!r} points outside the repository"
    if not path.exists():
        return f"{target!r}: no such file or folder"
    if fragment and path.suffix == ".md" and unquote(fragment) not in heading_anchors(path):
        return f"{target!r}: no heading #{fragment} in {path.relative_to(root.resolve())}"
    return None


def markdown_problems(source: Path, root: Path) -> list[str]:
    """Every dead or outside link of one Markdown file, as 'file:line: problem'."""
    out = []
    for number, target in markdown_links(source):
        problem = link_problems(source, target, root)
        if problem:
            out.append(f"{source.relative_to(root)}:{number}: {problem}")
    return out


def docs_mention_problems(source: Path, root: Path) -> list[str]:
    """Every mention of docs/NAME.md[#fragment] in a text file that names no page or no heading."""
    out = []
    for number, line in enumerate(source.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        for match in _DOCS_MENTION.finditer(line):
            page = root / "docs" / match.group(1)
            fragment = (match.group(2) or "")[1:]
            if not page.is_file():
                out.append(f"{source.relative_to(root)}:{number}: docs/{match.group(1)} does not exist")
            elif fragment and fragment not in heading_anchors(page):
                out.append(f"{source.relative_to(root)}:{number}: no heading #{fragment} in docs/{match.group(1)}")
    return out


def forbidden_problems(source: Path, root: Path) -> list[str]:
    """Every line of a text file that refers to one of the :data:`FORBIDDEN` outside files."""
    out = []
    for number, line in enumerate(source.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        for name in FORBIDDEN:
            if name in line:
                out.append(f"{source.relative_to(root)}:{number}: refers to {name}, which is not in the repository")
    return out


def project_text_files(root: Path = ROOT) -> list[Path]:
    """The project's .py, .md and .toml files: tracked or new (git), else every file outside skipped folders."""
    try:
        listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root,
                                capture_output=True, text=True, check=True).stdout.splitlines()  # fmt: skip
        candidates = [root / name for name in listed]
    except (OSError, subprocess.CalledProcessError):
        candidates = list(root.rglob("*"))
    return sorted(
        p for p in candidates
        if p.suffix in TEXT_SUFFIXES and p.is_file() and not SKIPPED_PARTS & set(p.relative_to(root).parts)
        and not p.relative_to(root).parts[:2] == ("benchmarks", "results")
    )  # fmt: skip


def documentation_files(root: Path = ROOT) -> list[Path]:
    """README.md, benchmarks/README.md and every Markdown page under docs/."""
    return [root / "README.md", root / "benchmarks" / "README.md", *sorted((root / "docs").rglob("*.md"))]


# --- the repository ------------------------------------------------------------------------


@pytest.mark.parametrize("page", documentation_files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_markdown_links_resolve_inside_the_repository(page):
    assert page.is_file(), f"{page.relative_to(ROOT)} is missing"
    problems = markdown_problems(page, ROOT)
    assert not problems, "dead links:\n" + "\n".join(problems)


def test_docs_references_in_code_and_docs_resolve():
    here = Path(__file__).resolve()  # its own examples name pages of the checker's test tree
    problems = [p for source in project_text_files() if source.resolve() != here
                for p in docs_mention_problems(source, ROOT)]  # fmt: skip
    assert not problems, "references to docs/ pages or headings that do not exist:\n" + "\n".join(problems)


def test_nothing_refers_to_a_file_outside_the_repository():
    files = project_text_files()
    assert any(f.name == "README.md" for f in files) and any(f.suffix == ".py" for f in files)
    problems = [p for source in files for p in forbidden_problems(source, ROOT)]
    assert not problems, "references to files outside the repository:\n" + "\n".join(problems)


def test_the_design_and_benchmark_pages_and_the_license_exist():
    for name in ("docs/design.md", "docs/benchmarks.md", "LICENSE"):
        assert (ROOT / name).is_file(), name
    assert "MIT License" in (ROOT / "LICENSE").read_text(encoding="utf-8")
    assert re.search(r'^license = "MIT"', (ROOT / "pyproject.toml").read_text(encoding="utf-8"), re.MULTILINE)


# --- the checker itself --------------------------------------------------------------------


def _tree(tmp_path: Path) -> Path:
    (tmp_path / "docs").mkdir()
    (tmp_path / "notebooks").mkdir()
    (tmp_path / "notebooks" / "intro.ipynb").write_text("{}", encoding="utf-8")
    (tmp_path / "docs" / "page.md").write_text(
        "# A page\n\n## Peers' figures: LASA, protocol all\n\n## Twice\n\n## Twice\n\n"
        "```\n# not a heading\n[not a link](nowhere.md)\n```\n", encoding="utf-8")  # fmt: skip
    return tmp_path


def test_the_checker_accepts_good_links(tmp_path):
    root = _tree(tmp_path)
    readme = root / "README.md"
    readme.write_text(
        "[page](docs/page.md), [figures](docs/page.md#peers-figures-lasa-protocol-all), [again](docs/page.md#twice-1),\n"
        "![image](docs/page.md \"title\"), [top](#intro), [web](https://example.org/x?y=1), `[code](missing.md)`,\n"
        "[notebook](docs/notebooks/intro.ipynb)\n\n# Intro\n\n[ref]: docs/page.md#a-page\n", encoding="utf-8")  # fmt: skip
    assert markdown_problems(readme, root) == []


def test_the_checker_flags_dead_links(tmp_path):
    root = _tree(tmp_path)
    readme = root / "README.md"
    readme.write_text(
        "[missing](docs/missing.md)\n[bad anchor](docs/page.md#no-such-heading)\n[own anchor](#nope)\n"
        "[outside](../elsewhere/README.md)\n[web](https://no-dot/x)\n[scheme](ftp://example.org/f)\n"
        "[third](docs/page.md#twice-2)\n[ref]: docs/gone.md\n", encoding="utf-8")  # fmt: skip
    problems = markdown_problems(readme, root)
    assert len(problems) == 8, problems
    assert [int(p.split(":")[1]) for p in problems] == [1, 2, 3, 4, 5, 6, 7, 8]
    assert "no such file" in problems[0] and "no heading #no-such-heading" in problems[1]
    assert "outside the repository" in problems[3]


def test_the_checker_flags_outside_references_and_unknown_docs_headings(tmp_path):
    root = _tree(tmp_path)
    code = root / "module.py"
    code.write_text(
        f'"""See {FORBIDDEN[0]} section 2 and ``../{FORBIDDEN[2]}/x.txt``."""\n'
        "# docs/page.md#twice is fine, docs/page.md#gone is not, nor docs/other.md\n"
        "DATA = '--data ../shared/data/robottasks'  # a data path: allowed\n", encoding="utf-8")  # fmt: skip
    assert len(forbidden_problems(code, root)) == 2
    problems = docs_mention_problems(code, root)
    assert len(problems) == 2 and "#gone" in problems[0] and "docs/other.md does not exist" in problems[1]


@pytest.mark.parametrize(("heading", "slug"), [
    ("Recorded poses: robottasks", "recorded-poses-robottasks"),
    ("Stopping and resuming (every benchmark)", "stopping-and-resuming-every-benchmark"),
    ("The `cdsp-sd` convex steps", "the-cdsp-sd-convex-steps"),
    ("Peers' figures", "peers-figures"),
    ("A [link](x.md) and *emphasis*", "a-link-and-emphasis"),
    ("snake_case stays", "snake_case-stays"),
])  # fmt: skip
def test_github_slugs(heading, slug):
    assert github_slug(heading) == slug
