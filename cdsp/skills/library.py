"""A skill library: a folder of model files, one per skill, and an index that describes them.

``LIBDIR/index.json`` (format ``cdsp-library``, version 1) holds, per skill: its kind, source,
fit options, the method that won, the certificate in brief, the fit error, the reproduction
error, convergence, fit time, the model file's name and SHA-256, and for a tuned skill the
table of candidates (:mod:`cdsp.skills.tuning`). A skill whose fit failed is listed with its
error. ``LIBDIR/<skill>.json`` are ordinary model files (``cdsp info``, ``cdsp.load``).

Each skill is written the moment its fit finishes: the model file first, then the index, both
atomically; so an interrupted run keeps every finished skill, and a failed or interrupted run
loses nothing that was in the library before (a refit that fails keeps the earlier model and
notes the failed attempt). Fitting into an existing library adds skills and replaces those of
the same name.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from cdsp.exceptions import CdspError, LibraryError
from cdsp.executor import parse_executor
from cdsp.skills.skill import NAME, Skill, check_unique

INDEX = "index.json"
FORMAT = "cdsp-library"
VERSION = 1


def read_library(folder: str | os.PathLike) -> dict[str, Any]:
    """The library's index document, checked: ``{"format", "version", "skills": {name: entry}}``.

    Raises:
        LibraryError: No index, not JSON, another format or a newer version, or a malformed entry.
    """
    folder = Path(folder)
    path = folder / INDEX
    if not path.is_file():
        what = "no such folder" if not folder.exists() else f"no {INDEX} in it"
        raise LibraryError(f"{folder} is not a cdsp skill library ({what}; 'cdsp library fit ... --out {folder}' makes one)")
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LibraryError(f"{path}: cannot read the library index: {exc}") from exc
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise LibraryError(f"{path}: not a cdsp library index (expected \"format\": \"{FORMAT}\")")
    if not isinstance(document.get("version"), int) or document["version"] > VERSION:
        raise LibraryError(f"{path}: library format version {document.get('version')!r}; this cdsp reads versions <= {VERSION}")
    skills = document.get("skills")
    if not isinstance(skills, dict) or any(not isinstance(e, dict) or not NAME.fullmatch(str(n)) for n, e in skills.items()):
        raise LibraryError(f"{path}: expected \"skills\": an object of skill name -> entry")
    return document


def load_skill(folder: str | os.PathLike, name: str) -> Any:
    """The model of skill ``name``, loaded (its certificate checked) after checking its file's SHA-256 against the index.

    Raises:
        LibraryError: Unknown or failed skill, a model file edited since the index was written,
            or a model that fails its check.
    """
    from cdsp.io import load

    folder = Path(folder)
    entry = read_library(folder)["skills"].get(name)
    if entry is None:
        raise LibraryError(f"{folder}: no skill named {name!r}")
    if "model_file" not in entry:
        raise LibraryError(f"{folder}: skill {name!r} has no model (its fit failed: {entry.get('error')})")
    path = folder / entry["model_file"]
    if not path.is_file():
        raise LibraryError(f"{path}: the model file of skill {name!r} is missing")
    digest = file_sha256(path)
    if digest != entry.get("sha256"):
        raise LibraryError(f"{path}: the model file changed since the library index was written "
                           f"(SHA-256 {digest[:12]}..., the index says {str(entry.get('sha256'))[:12]}...): refit the skill")  # fmt: skip
    try:
        return load(path)
    except CdspError as exc:
        raise LibraryError(str(exc)) from exc


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def fit_library(
    skills: Sequence[Skill],
    out: str | os.PathLike,
    *,
    options: Mapping[str, Any] | None = None,
    per_skill: Mapping[str, Mapping[str, Any]] | None = None,
    notes: Mapping[str, Mapping[str, Any]] | None = None,
    failures: Sequence[Mapping[str, Any]] = (),
    executor: Any = None,
    jobs: int = 2,
    progress: bool = True,
    resume: bool = False,
) -> dict[str, Any]:
    """Fit every skill (one task each) into the library ``out``; returns the index document.

    Args:
        skills: The skills (unique names).
        out: The library folder: created if missing; an existing library is added to.
        options: Fit options for every skill (method, n_components, gamma, seed, ...).
        per_skill: Options of particular skills, over ``options``.
        notes: Entries to add to a skill's index entry (``{"tuning": ...}``).
        failures: Skills that could not be read (:func:`~cdsp.skills.skill.read_skills`), listed as failed.
        executor, jobs, progress: As for :func:`cdsp.bench.runner.run_tasks`.
        resume: Keep, without refitting, each skill the library already holds fitted from the
            same data (``data_sha256``) with the same options (a stopped run continues).

    Raises:
        LibraryError: ``out`` holds files but is not a library, or its index is unreadable.
        BenchmarkInterrupted: SIGINT / SIGTERM: the skills finished so far are in the library.
    """
    from cdsp.bench.runner import run_tasks
    from cdsp.skills.fitting import fit_skill

    skills = check_unique(skills) if skills or not failures else []
    parse_executor(executor).check_installed()  # before the library folder is touched
    folder, document = open_for_writing(out)
    for failure in failures:
        add_entry(folder, document, dict(failure))
    options, per_skill, notes = dict(options or {}), dict(per_skill or {}), dict(notes or {})
    tasks = [(skill, {**options, **per_skill.get(skill.name, {})}) for skill in skills]
    if resume:
        done = [i for i, (skill, task_options) in enumerate(tasks) if _fitted_already(document, skill, task_options)]
        if progress and done:
            print(f"library: {len(done)} of {len(tasks)} skill(s) already fitted from the same data and options in "
                  f"{folder}: kept", file=sys.stderr)  # fmt: skip
        for i in done:  # the tuning notes of this run still apply to the kept model
            name = skills[i].name
            document["skills"][name] = {**document["skills"][name], **notes.get(name, {})}
        _write_index(folder, document)
        skills = [skill for i, skill in enumerate(skills) if i not in done]
        tasks = [task for i, task in enumerate(tasks) if i not in done]

    def keep(index: int, result: Any) -> None:
        skill = skills[index]
        entry = result if isinstance(result, dict) else _failed(skill, tasks[index][1], result)
        add_entry(folder, document, {**entry, **notes.get(skill.name, {})})

    run_tasks(fit_skill, tasks, jobs=jobs, progress=progress, desc="library", executor=executor,
              describe=describe_entry, on_result=keep)  # fmt: skip
    return document


def _fitted_already(document: Mapping[str, Any], skill: Skill, options: Mapping[str, Any]) -> bool:
    from cdsp.io import to_jsonable

    entry = document["skills"].get(skill.name)
    return (entry is not None and entry.get("status") == "ok" and "last_attempt" not in entry
            and entry.get("data_sha256") == skill.digest()
            and entry.get("options") == to_jsonable({**skill.fit_options, **options}))  # fmt: skip


def open_for_writing(out: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """The library folder (created when missing) and its index document (a new one when empty)."""
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise LibraryError(f"{folder} is a file; a skill library is a folder: choose another --out")
    if (folder / INDEX).exists():
        return folder, read_library(folder)
    if folder.is_dir() and any(folder.iterdir()):
        raise LibraryError(f"{folder} holds files but no {INDEX}: it is not a cdsp skill library; choose a new or empty --out")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LibraryError(f"cannot create the library folder {folder}: {exc.strerror or exc}") from exc
    document = {"format": FORMAT, "version": VERSION, "skills": {}}
    _write_index(folder, document)
    return folder, document


def add_entry(folder: Path, document: dict[str, Any], record: dict[str, Any]) -> dict[str, Any]:
    """Write a finished skill's model file (its certificate checked again) and its index entry."""
    from cdsp.io import nested_from_dict, save

    entry = {key: value for key, value in record.items() if key != "model"}
    name = entry["name"]
    if record.get("status") == "ok":
        try:
            primitive = nested_from_dict(record["model"])  # the constructors check the certificate
            path = save(primitive, folder / f"{name}.json")
        except (CdspError, OSError) as exc:
            entry = {**entry, "status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        else:
            entry.update(model_file=path.name, sha256=file_sha256(path))
    earlier = document["skills"].get(name)
    if entry.get("status") != "ok" and earlier is not None and "model_file" in earlier:
        # the model that was there stays, and says that a new fit failed
        entry = {**earlier, "last_attempt": {"status": "failed", "error": entry.get("error"), "options": entry.get("options")}}
    document["skills"][name] = entry
    document["skills"] = dict(sorted(document["skills"].items()))
    _write_index(folder, document)
    return entry


def _failed(skill: Skill, options: Mapping[str, Any], error: BaseException) -> dict[str, Any]:
    from cdsp.io import to_jsonable

    return {"name": skill.name, "kind": skill.kind, "source": skill.source,
            "options": to_jsonable({**skill.fit_options, **options}), "n_demos": len(skill.demos),
            "n_samples": skill.n_samples, "data_sha256": skill.digest(), "status": "failed",
            "error": f"{type(error).__name__}: {error}"}  # fmt: skip


def _write_index(folder: Path, document: Mapping[str, Any]) -> None:
    from cdsp.io import strict_jsonable, write_json_atomic

    write_json_atomic(strict_jsonable(dict(document)), folder / INDEX)


def describe_entry(entry: Any) -> str:
    """One line for a finished skill (the progress output)."""
    if not isinstance(entry, dict):
        return f"failed: {entry}"
    if entry.get("status") != "ok":
        return f"{entry['name']}: FAILED ({entry.get('error')})"
    repro = entry.get("reproduction_error", {})
    main = "dtwd" if "dtwd" in repro else next(iter(repro), None)
    error = f", {main} {repro[main]:.4g}" if main else ""
    state = "converged" if entry.get("converged") else "NOT converged"
    return f"{entry['name']}: {entry.get('method')} {entry['kind']}{error}, {state}, fit {entry.get('fit_s', 0.0):.2f} s"

