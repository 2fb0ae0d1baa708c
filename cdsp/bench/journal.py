"""The task journal of a benchmark run: every finished task on disk at once, and resuming.

A run with an output folder DIR keeps:

- ``DIR/tasks/run.json``: the run's identity, i.e. what decides its results (the benchmark,
  its settings: tasks, methods, options, seeds; a digest of the cdsp source; the versions of
  Python and the numerical libraries), its start time and the wall seconds of its sessions;
- ``DIR/tasks/<task>.json``: one finished task's record with the digest of the identity it
  belongs to, written atomically the moment the task finishes, and ``DIR/tasks/<task>.npz``
  its figure data, written just before (a task is finished once its ``.json`` exists);
- ``DIR/results.json``: written when the run starts, when it stops and when it ends.
  ``"complete"`` says whether every task is in it and ``"missing"`` lists the others.

A new run in DIR first moves an earlier run's ``results.json``, ``tasks/`` and figures into
``DIR/previous/`` (replacing what was there), so nothing of another run looks current.
``resume=True`` reuses the finished tasks of DIR's run when its identity is the current one,
and refuses with the differences named otherwise. Reused and new records take the same path
(strict JSON values, read back unchanged), so a resumed run's ``results.json`` equals an
uninterrupted one's except for the wall-clock fields :data:`TIMING_KEYS`; a reused task keeps
the timings it was measured with.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import importlib.metadata
import json
import os
import platform
import re
import shutil
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.exceptions import ParameterError

#: Keys of results documents that hold wall-clock measurements or dates: they differ between
#: two runs of the same configuration, and only they (:func:`without_timing`).
TIMING_KEYS = frozenset({
    "wall_s", "started", "started_utc",  # the run
    "fit_s", "solve_s", "seconds", "rollout_s", "rollout_us_per_step",  # a task, primitive.info
    "match_s", "first_fit_s",  # cdsp-warp's info: its matching, its first fit before a refit
    "median_fit_s", "max_fit_s", "fit_s_median", "fit_s_max",  # summaries
    "median_frame_ms",  # intent: compute time per frame
})  # fmt: skip

#: Libraries whose versions are part of a run's identity.
LIBRARIES = ("numpy", "scipy", "casadi", "scikit-learn", "movement-primitives")

_TASK_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
_MANIFEST = "run.json"


def without_timing(value: Any) -> Any:
    """``value`` (a results document) without the entries named in :data:`TIMING_KEYS`, at any depth."""
    if isinstance(value, Mapping):
        return {key: without_timing(item) for key, item in value.items() if key not in TIMING_KEYS}
    if isinstance(value, (list, tuple)):
        return [without_timing(item) for item in value]
    return value


@functools.lru_cache(maxsize=1)
def source_digest() -> str:
    """A digest of the cdsp package's Python source: a resumed run must run the same code."""
    import cdsp

    root = Path(cdsp.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def run_identity(benchmark: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """What decides a run's results: the benchmark, its ``settings``, the code and the libraries."""
    from cdsp.io import strict_jsonable

    versions: dict[str, Any] = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {"benchmark": benchmark, "settings": strict_jsonable(dict(settings)), "code": source_digest(),
            "versions": versions}  # fmt: skip


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (a data file's identity, wherever it lies)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()[:16]


def read_records(tasks_dir: Path, task_ids: Sequence[str], digest: str) -> dict[str, dict[str, Any]]:
    """The records of the tasks of run ``digest`` stored in ``tasks_dir``; a missing, unreadable
    or foreign task file (another run's) counts as not finished."""
    records: dict[str, dict[str, Any]] = {}
    for task_id in task_ids:
        try:
            stored = json.loads((tasks_dir / f"{task_id}.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(stored, dict) and stored.get("task") == task_id and stored.get("run") == digest:
            records[task_id] = stored["record"]
    return records


def read_arrays(tasks_dir: Path, task_id: str) -> dict[str, np.ndarray] | None:
    """A stored task's figure data (``tasks_dir/<task>.npz``), or None if it has none."""
    path = tasks_dir / f"{task_id}.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        return {name: data[name] for name in data.files}


class Journal:
    """The finished tasks of one benchmark run, in ``out_dir/tasks/`` (or in memory without ``out_dir``).

    Args:
        out_dir: The run's output folder (created if missing), or None to keep nothing on disk.
        identity: :func:`run_identity` of the run.
        task_ids: The run's tasks, in the order of its results; each a file-name-safe string.
        resume: Reuse the finished tasks of the run in ``out_dir`` (which must have the same
            identity); without an earlier run there, start a new one.
        outputs: Glob patterns of the figures the benchmark writes in ``out_dir`` (moved to
            ``previous/`` with the rest of an earlier run).
        progress: Say on stderr what happened to an earlier run.

    Raises:
        ParameterError: ``resume`` and the earlier run has another identity (the message
            names the differences), or its ``run.json`` cannot be read; ``resume`` without
            ``out_dir``; a bad task id.
    """

    def __init__(
        self,
        out_dir: str | os.PathLike | None,
        identity: Mapping[str, Any],
        task_ids: Sequence[str],
        *,
        resume: bool = False,
        outputs: Sequence[str] = (),
        progress: bool = True,
    ) -> None:
        from cdsp.io import strict_jsonable

        self.identity = strict_jsonable(dict(identity))
        self.digest = hashlib.sha256(json.dumps(self.identity, sort_keys=True).encode()).hexdigest()[:16]
        self.task_ids = list(task_ids)
        bad = [t for t in self.task_ids if not _TASK_ID.fullmatch(t) or t == Path(_MANIFEST).stem]
        if bad or len(set(self.task_ids)) != len(self.task_ids):
            raise ParameterError(f"task ids must be unique file-name-safe names, got {bad or self.task_ids}")
        self.out = Path(out_dir) if out_dir is not None else None
        self.started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
        self.earlier_wall_s = 0.0
        self._tic = time.perf_counter()
        self._records: dict[str, dict[str, Any]] = {}
        self._arrays: dict[str, dict[str, np.ndarray]] = {}
        self.resumed = False
        if self.out is None:
            if resume:
                raise ParameterError("resume needs the output folder of the run to resume (--out DIR)")
        else:
            self.out.mkdir(parents=True, exist_ok=True)
            manifest = self.tasks_dir / _MANIFEST
            if resume and manifest.is_file():
                self._reopen(manifest)
            else:
                if resume and progress:
                    print(f"nothing to resume in {self.out}: starting a new run", file=sys.stderr)
                self._set_aside(outputs, progress)
                self.tasks_dir.mkdir()
                self._write_manifest()
        self.n_reused = len(self._records)

    # ------------------------------------------------------------------ opening

    @property
    def tasks_dir(self) -> Path:
        """Where the finished tasks are (``out_dir/tasks``)."""
        if self.out is None:
            raise ParameterError("a journal without an output folder keeps no task files")
        return self.out / "tasks"

    def _reopen(self, manifest: Path) -> None:
        try:
            earlier = json.loads(manifest.read_text(encoding="utf-8"))
            identity, started, wall_s = earlier["identity"], str(earlier["started"]), float(earlier["wall_s"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ParameterError(f"cannot resume the run in {self.out}: {manifest} is unreadable ({exc}); "
                                 "run without --resume to start a new run there") from exc  # fmt: skip
        if identity != self.identity:
            raise ParameterError(
                f"cannot resume the run in {self.out}: it was started with another configuration ("
                + "; ".join(_differences(identity, self.identity))
                + "). Resume with the same options, or run without --resume to start a new run there "
                f"(the earlier one is then moved to {self.out / 'previous'})"
            )
        self.started, self.earlier_wall_s, self.resumed = started, wall_s, True
        self._records.update(read_records(self.tasks_dir, self.task_ids, self.digest))  # the others run again

    def _set_aside(self, outputs: Sequence[str], progress: bool) -> None:
        """Move an earlier run's results, tasks and figures to ``previous/``."""
        assert self.out is not None
        earlier = [self.out / "results.json", self.out / "tasks"]
        earlier += sorted(path for pattern in outputs for path in self.out.glob(pattern))
        earlier = [path for path in dict.fromkeys(earlier) if path.exists()]
        if not earlier:
            return
        previous = self.out / "previous"
        if previous.is_dir():
            shutil.rmtree(previous)
        else:
            previous.unlink(missing_ok=True)
        previous.mkdir()
        for path in earlier:
            os.replace(path, previous / path.name)
        if progress:
            hint = "; --resume continues a stopped run instead" if self.out / "tasks" in earlier else ""
            print(f"moved the earlier run in {self.out} ({', '.join(p.name for p in earlier)}) to {previous}{hint}",
                  file=sys.stderr)  # fmt: skip

    def _write_manifest(self) -> None:
        from cdsp.io import write_json_atomic

        write_json_atomic({"identity": self.identity, "digest": self.digest, "started": self.started,
                           "wall_s": self.wall_s, "tasks": self.task_ids}, self.tasks_dir / _MANIFEST)  # fmt: skip

    # ------------------------------------------------------------------ tasks

    def has(self, task_id: str) -> bool:
        """Whether the task is finished (in this session or an earlier one)."""
        return task_id in self._records

    def record(self, task_id: str) -> dict[str, Any]:
        """A finished task's record, as stored (strict JSON values)."""
        return self._records[task_id]

    def records(self) -> list[dict[str, Any]]:
        """The finished tasks' records, in the run's task order."""
        return [self._records[t] for t in self.task_ids if t in self._records]

    def missing(self) -> list[str]:
        """The tasks not finished yet, in order."""
        return [t for t in self.task_ids if t not in self._records]

    def arrays(self, task_id: str) -> dict[str, np.ndarray] | None:
        """A finished task's figure data, or None if it has none."""
        if self.out is None:
            return self._arrays.get(task_id)
        return read_arrays(self.tasks_dir, task_id)

    def save(self, task_id: str, record: Mapping[str, Any], arrays: Mapping[str, np.ndarray] | None = None) -> None:
        """Keep a finished task: its figure data, then its record (each file atomically)."""
        from cdsp.io import replacing, strict_jsonable, write_json_atomic

        if task_id not in self.task_ids:
            raise ParameterError(f"unknown task {task_id!r}")
        record = strict_jsonable(dict(record))
        if self.out is None:
            if arrays is not None:
                self._arrays[task_id] = {k: np.asarray(v) for k, v in arrays.items()}
        else:
            if arrays is not None:
                with replacing(self.tasks_dir / f"{task_id}.npz", suffix=".npz") as tmp:
                    np.savez_compressed(tmp, **{k: np.asarray(v) for k, v in arrays.items()})
            write_json_atomic({"task": task_id, "run": self.digest, "record": record},
                              self.tasks_dir / f"{task_id}.json")  # fmt: skip
        self._records[task_id] = record

    # ------------------------------------------------------------------ the run

    @property
    def wall_s(self) -> float:
        """Wall seconds of the run: its earlier sessions and this one so far."""
        return self.earlier_wall_s + (time.perf_counter() - self._tic)

    def end_session(self) -> None:
        """Record this session's wall time in ``run.json`` (the next resume adds to it)."""
        if self.out is not None:
            self._write_manifest()

    def write_results(self, document: Mapping[str, Any]) -> None:
        """Write ``out_dir/results.json`` atomically (nothing without ``out_dir``)."""
        from cdsp.io import write_json_atomic

        if self.out is not None:
            write_json_atomic(document, self.out / "results.json")


def run_journaled(
    journal: Journal,
    function: Callable[..., Any],
    tasks: Sequence[tuple[Any, ...]],
    build: Callable[[list[dict[str, Any]]], dict[str, Any]],
    *,
    store: Callable[[str, Any], tuple[Mapping[str, Any], Mapping[str, np.ndarray] | None]],
    jobs: int,
    progress: bool,
    desc: str,
    describe: Callable[[Any], str] | None = None,
    executor: Any = None,
) -> dict[str, Any]:
    """Run the journal's unfinished tasks and return the results document (also written to results.json).

    Args:
        journal: The run's journal; ``tasks[i]`` are the arguments of ``journal.task_ids[i]``.
        function: The task function (module level, for the worker processes).
        tasks: Its argument tuples, one per task id.
        build: Finished records (in task order) -> the results document, without
            ``complete``, ``missing`` and ``wall_s``, which are added here.
        store: ``(task id, result)`` -> ``(record, figure arrays or None)``; ``result`` may
            be the exception the task raised.
        jobs, progress, desc, describe, executor: As for :func:`~cdsp.bench.runner.run_tasks`.

    Raises:
        BenchmarkInterrupted: On SIGINT / SIGTERM, after ``results.json`` has been written
            with what finished (``done``, ``total`` and ``folder`` are set on it).
    """
    from cdsp.bench.runner import BenchmarkInterrupted, run_tasks, stop_on_signals
    from cdsp.io import strict_jsonable

    if len(tasks) != len(journal.task_ids):
        raise ParameterError(f"expected one argument tuple per task ({len(journal.task_ids)}), got {len(tasks)}")

    def document() -> dict[str, Any]:
        out = dict(build(journal.records()))
        out.update(complete=not journal.missing(), missing=journal.missing(), wall_s=journal.wall_s)
        return strict_jsonable(out)

    with stop_on_signals() as stop:
        pending = [(task_id, args) for task_id, args in zip(journal.task_ids, tasks) if not journal.has(task_id)]
        if progress and journal.resumed:
            print(f"{desc}: {journal.n_reused} of {len(tasks)} task(s) reused from {journal.tasks_dir}, "
                  f"{len(pending)} to run", file=sys.stderr)  # fmt: skip
        journal.write_results(document())  # at once: no results of an earlier run stay in place

        def keep(index: int, result: Any) -> None:
            task_id = pending[index][0]
            journal.save(task_id, *store(task_id, result))

        try:
            run_tasks(function, [args for _, args in pending], jobs=jobs, progress=progress, desc=desc,
                      describe=describe, on_result=keep, reused=journal.n_reused, executor=executor)  # fmt: skip
        except BaseException as exc:
            if stop is not None:
                stop.acknowledge()  # a second Ctrl-C must not cut the partial results.json
            journal.end_session()
            journal.write_results(document())
            if isinstance(exc, BenchmarkInterrupted):
                exc.done, exc.total = len(journal.records()), len(tasks)
                exc.folder = journal.tasks_dir if journal.out is not None else None
            raise
        journal.end_session()
        final = document()
        journal.write_results(final)
    return final


def _differences(earlier: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """``"name: X there, Y now"`` for every entry that differs between two identities."""
    flat_earlier, flat_now = _flatten(earlier), _flatten(now)
    names = list(dict.fromkeys([*flat_now, *flat_earlier]))
    out = []
    for name in names:
        there, here = flat_earlier.get(name, _UNSET), flat_now.get(name, _UNSET)
        if there != here:
            label = "code (digest of the cdsp source)" if name == "code" else name
            out.append(f"{label}: {_show(there)} there, {_show(here)} now")
    return out or ["the stored identity differs"]


_UNSET = object()


def _show(value: Any) -> str:
    return "not set" if value is _UNSET else repr(value)


def _flatten(value: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, item in value.items():
        name = key if prefix in ("", "settings.") else f"{prefix}{key}"
        if prefix == "" and key == "settings" and isinstance(item, Mapping):
            out.update(_flatten(item, "settings."))
        elif isinstance(item, Mapping):
            out.update(_flatten(item, f"{name}."))
        else:
            out[name] = item
    return out
