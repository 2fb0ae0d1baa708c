"""Choose a skill's method, K and gamma by leave-one-demonstration-out reproduction error, then refit.

For every candidate (method, K, gamma) of the grid and every demonstration of the skill, one task
fits on the other demonstrations and reproduces the held-out one from its start, towards its own
goal (:func:`cdsp.skills.fitting.score`). A candidate's score is the mean over the folds of the
held-out reproduction error (``dtwd`` by default: the DTW distance, which applies in any
dimension; ``sea`` the swept error area; ``ori_err`` the mean angle for orientations). A candidate
with a failed fit or a reproduction that does not reach the goal in some fold ranks after every
candidate without one. The best candidate is refitted on all demonstrations into the library
(:func:`cdsp.skills.library.fit_library`), with the whole table in its index entry (``tuning``).

Only training demonstrations are used: the held-out one of a fold is never seen by that fold's fit.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from cdsp.exceptions import CdspError, ParameterError
from cdsp.executor import parse_executor
from cdsp.skills.skill import Skill, check_unique

#: The default grid: cdsp.fit's candidate K (6, 8, 10) and gamma around its default 1.
DEFAULT_COMPONENTS = (6, 8, 10)
DEFAULT_GAMMAS = (0.5, 1.0, 2.0)
DEFAULT_METHODS = ("cdsp",)

SCORES = ("dtwd", "sea", "ori_err")


@dataclass(frozen=True)
class Candidate:
    """One point of the grid."""

    method: str
    n_components: int
    gamma: float

    def options(self) -> dict[str, Any]:
        return {"method": self.method, "n_components": self.n_components, "gamma": self.gamma}

    def label(self) -> str:
        return f"{self.method} K={self.n_components} gamma={self.gamma:g}"


def candidate_grid(methods: Sequence[str] = DEFAULT_METHODS, components: Sequence[int] = DEFAULT_COMPONENTS,
                   gammas: Sequence[float] = DEFAULT_GAMMAS) -> list[Candidate]:  # fmt: skip
    """Every (method, K, gamma), checked: known certified methods, K >= 1, gamma > 0."""
    from cdsp.methods import NAMES

    unknown = [m for m in methods if m not in NAMES]
    if unknown or not methods:
        raise ParameterError(f"expected tune methods from {', '.join(NAMES)}, got {list(methods)}")
    if not components or any(isinstance(k, bool) or int(k) != k or k < 1 for k in components):
        raise ParameterError(f"expected tune components: positive integers, got {list(components)}")
    if not gammas or any(not (isinstance(g, (int, float)) and math.isfinite(g) and g > 0) for g in gammas):
        raise ParameterError(f"expected tune gammas: positive numbers, got {list(gammas)}")
    return [Candidate(m, int(k), float(g)) for m in dict.fromkeys(methods) for k in dict.fromkeys(components)
            for g in dict.fromkeys(gammas)]  # fmt: skip


def default_score(kind: str) -> str:
    return "ori_err" if kind == "orientation" else "dtwd"


def fold_task(skill: Skill, candidate: Candidate, fold: int, score_name: str, seed: int) -> dict[str, Any]:
    """Fit ``candidate`` on every demonstration of ``skill`` but ``fold``; score the reproduction of ``fold``."""
    from cdsp.skills.fitting import fit_primitive, score

    train = [demo for i, demo in enumerate(skill.demos) if i != fold]
    held_out = skill.demos[fold]
    tic = time.perf_counter()
    try:
        primitive = fit_primitive(skill.kind, train, {**skill.fit_options, **candidate.options(), "seed": seed})
        if skill.kind == "position":
            primitive = primitive.with_goal(held_out.x[-1])
        scores = score(skill.kind, primitive, [held_out])
    except CdspError as exc:
        return {"fold": fold, "error": f"{type(exc).__name__}: {exc}", "seconds": time.perf_counter() - tic}
    value = scores["reproduction_error"].get(score_name)
    if value is None:
        return {"fold": fold, "error": f"the score {score_name!r} does not apply to a {skill.kind} skill"}
    return {"fold": fold, "score": float(value), "converged": bool(scores["converged"]), "seconds": time.perf_counter() - tic}


def candidate_table(candidates: Sequence[Candidate], folds: Mapping[tuple[int, int], Any], n_folds: int) -> list[dict[str, Any]]:
    """One row per candidate: scores per fold, mean, failed and unconverged folds, rank (1 = chosen)."""
    rows = []
    for c, candidate in enumerate(candidates):
        results = [folds[(c, f)] for f in range(n_folds)]
        failed = [r if isinstance(r, dict) else {"error": f"{type(r).__name__}: {r}"} for r in results]
        scores = [r.get("score") for r in failed]
        errors = [r["error"] for r in failed if "error" in r]
        unconverged = sum(1 for r in failed if "error" not in r and not r.get("converged"))
        finite = [s for s in scores if s is not None and math.isfinite(s)]
        mean = float(np.mean(finite)) if len(finite) == n_folds else math.inf
        rows.append({**candidate.options(), "label": candidate.label(), "scores": scores, "mean": mean,
                     "failed_folds": len(errors), "unconverged_folds": unconverged,
                     "errors": sorted(set(errors))})  # fmt: skip
    order = sorted(range(len(rows)), key=lambda i: (rows[i]["failed_folds"] + rows[i]["unconverged_folds"] > 0,
                                                   rows[i]["mean"], i))  # fmt: skip
    for rank, i in enumerate(order, start=1):
        rows[i]["rank"] = rank
    return rows


def tune_library(
    skills: Sequence[Skill],
    out: str | os.PathLike,
    *,
    candidates: Sequence[Candidate] | None = None,
    score: str | None = None,
    seed: int = 0,
    executor: Any = None,
    jobs: int = 2,
    progress: bool = True,
    resume: bool = False,
    failures: Sequence[Mapping[str, Any]] = (),
) -> dict[str, Any]:
    """Tune every skill over ``candidates`` and refit the chosen ones into the library ``out``.

    Args:
        skills: The skills; each needs at least 2 demonstrations (one is held out per fold).
        out: The library folder (as for :func:`~cdsp.skills.library.fit_library`).
        candidates: The grid (default :func:`candidate_grid`'s: cdsp, K 6/8/10, gamma 0.5/1/2).
        score: ``"dtwd"``, ``"sea"`` or ``"ori_err"``; default ``dtwd`` (``ori_err`` for orientations).
        seed: The fits' random seed.
        executor, jobs, progress: As for :func:`cdsp.bench.runner.run_tasks`; every fold of every
            candidate of every skill is one task, then every refit.
        resume: Reuse the folds finished by a stopped tune of the same skills, grid, score and seed
            (kept in ``out/tuning/`` as each finishes: :class:`~cdsp.bench.journal.Journal`), and
            keep the refits already in the library.
        failures: Skills that could not be read (:func:`~cdsp.skills.skill.read_skills`), listed as failed.

    Returns:
        The library's index document; each tuned skill's entry has ``tuning``:
        ``{"score", "folds", "candidates": [rows], "chosen", "chosen_complete"}``. Every fold's
        record is in ``out/tuning/results.json``.

    Raises:
        ParameterError: A bad grid or score; ``resume`` with a stopped tune of another configuration.
        LibraryError: ``out`` is not a library.
        BenchmarkInterrupted: SIGINT / SIGTERM: the finished folds are kept in ``out/tuning/``,
            the skills refitted so far in the library.
    """
    from cdsp.bench.journal import Journal, run_identity, run_journaled
    from cdsp.skills.library import (
        add_entry,
        fit_library,
        open_for_writing,
        read_library,
    )

    skills = check_unique(skills) if skills or not failures else []
    candidates = list(candidates) if candidates is not None else candidate_grid()
    if score is not None and score not in SCORES:
        raise ParameterError(f"expected a tune score from {', '.join(SCORES)}, got {score!r}")
    parse_executor(executor).check_installed()
    folder, document = open_for_writing(out)  # refused before the work
    for failure in failures:
        add_entry(folder, document, dict(failure))
    tunable = [s for s in skills if len(s.demos) >= 2]
    for skill in skills:
        if len(skill.demos) < 2:
            add_entry(folder, document, {"name": skill.name, "kind": skill.kind, "source": skill.source,
                                         "n_demos": len(skill.demos), "data_sha256": skill.digest(), "status": "failed",
                                         "error": "tuning needs at least 2 demonstrations (each fold holds one out); "
                                                  "fit it with 'cdsp library fit'"})  # fmt: skip
    scores = {s.name: score or default_score(s.kind) for s in tunable}
    keys = [(s, c, f) for s, skill in enumerate(tunable) for c in range(len(candidates)) for f in range(len(skill.demos))]
    task_ids = [f"{tunable[s].name}.{candidates[c].method}.K{candidates[c].n_components}.g{candidates[c].gamma:g}.f{f}"
                for s, c, f in keys]  # fmt: skip
    settings = {"skills": {s.name: s.digest() for s in tunable}, "fit_options": {s.name: s.fit_options for s in tunable},
                "candidates": [c.label() for c in candidates], "scores": scores, "seed": seed}  # fmt: skip
    journal = Journal(folder / "tuning", run_identity("tune", settings), task_ids, resume=resume, progress=progress)

    def store(task_id: str, result: Any) -> tuple[dict[str, Any], None]:
        s, c, f = keys[task_ids.index(task_id)]
        record = result if isinstance(result, dict) else {"fold": f, "error": f"{type(result).__name__}: {result}"}
        return {"task": task_id, "skill": tunable[s].name, "candidate": candidates[c].label(), **record}, None

    def build(records: list[dict[str, Any]]) -> dict[str, Any]:
        return {"benchmark": "tune", "settings": settings, "folds": records}

    tasks = [(tunable[s], candidates[c], f, scores[tunable[s].name], seed) for s, c, f in keys]
    folds_document = run_journaled(journal, fold_task, tasks, build, store=store, jobs=jobs, progress=progress,
                                   desc="tune (folds)", executor=executor)  # fmt: skip
    by_task = {record["task"]: record for record in folds_document["folds"]}
    per_skill, notes = {}, {}
    for s, skill in enumerate(tunable):
        folds = {(c, f): by_task[task_ids[i]] for i, (k, c, f) in enumerate(keys) if k == s}
        table = candidate_table(candidates, folds, len(skill.demos))
        best = min(table, key=lambda row: row["rank"])
        per_skill[skill.name] = {"method": best["method"], "n_components": best["n_components"], "gamma": best["gamma"],
                                 "seed": seed}  # fmt: skip
        notes[skill.name] = {"tuning": {"score": scores[skill.name], "folds": len(skill.demos), "candidates": table,
                                        "chosen": best["label"],
                                        "chosen_complete": best["failed_folds"] + best["unconverged_folds"] == 0}}  # fmt: skip
    if tunable:
        fit_library(tunable, folder, per_skill=per_skill, notes=notes, executor=executor, jobs=jobs, progress=progress,
                    resume=resume)  # fmt: skip
    return read_library(folder)
