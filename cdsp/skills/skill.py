"""A skill: a named set of demonstrations of one motion, which becomes one model of a library.

Skills come from bundled LASA motions (:func:`lasa_skills`) or from recordings
(:func:`recording_skills`: one file holding several demonstrations, or one folder whose files are
the demonstrations of the skill, or a ROS 2 bag folder). The demonstrations are read here, in the
calling process, so a task on a remote worker needs no access to the files: what it is sent is
the skill itself (docs/scale.md gives the sizes).
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdsp.exceptions import ParameterError

#: Skill names are file names in the library folder: letters, digits, '.', '_', '-'.
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")

KINDS = ("position", "orientation", "pose")


@dataclass(frozen=True)
class Skill:
    """One skill's demonstrations.

    Attributes:
        name: The skill's name (its model is ``<name>.json`` in the library).
        kind: ``"position"``, ``"orientation"`` or ``"pose"``.
        demos: :class:`~cdsp.Demonstration` s (position) or :class:`~cdsp.PoseDemonstration` s.
        source: Where they came from, in words (``"LASA Angle"``, a path).
        fit_options: Keyword arguments of the fit that belong to the data (``align_goals``).
    """

    name: str
    kind: str
    demos: tuple[Any, ...]
    source: str
    fit_options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME.fullmatch(self.name):
            raise ParameterError(f"expected a skill name of letters, digits, '.', '_' and '-' (a file name), got {self.name!r}")
        if self.kind not in KINDS:
            raise ParameterError(f"expected a skill kind from {KINDS}, got {self.kind!r}")
        if len(self.demos) < 1:
            raise ParameterError(f"skill {self.name!r}: expected at least one demonstration, got none")
        object.__setattr__(self, "demos", tuple(self.demos))
        object.__setattr__(self, "fit_options", dict(self.fit_options))

    @property
    def n_samples(self) -> int:
        return int(sum(demo.n_samples for demo in self.demos))

    def digest(self) -> str:
        """SHA-256 (16 hex digits) of the kind and the demonstrations' samples: the skill's data, wherever it was read."""
        import hashlib

        import numpy as np

        digest = hashlib.sha256(self.kind.encode())
        for demo in self.demos:
            for name in ("t", "x", "position", "quaternion"):
                value = getattr(demo, name, None)
                if value is not None:
                    digest.update(name.encode() + np.ascontiguousarray(value, dtype=float).tobytes())
        return digest.hexdigest()[:16]


def check_unique(skills: Sequence[Skill]) -> list[Skill]:
    """The skills, refusing two of the same name (their models would overwrite each other)."""
    seen: dict[str, str] = {}
    for skill in skills:
        if skill.name in seen:
            raise ParameterError(f"two skills are named {skill.name!r} ({seen[skill.name]} and {skill.source}): "
                                 "rename a file or folder")  # fmt: skip
        seen[skill.name] = skill.source
    if not skills:
        raise ParameterError("expected at least one skill, got none")
    return list(skills)


def lasa_skills(names: Sequence[str] | str | None = None) -> list[Skill]:
    """Bundled LASA motions as skills (``None`` or ``"all"``: all 30), named as LASA names them."""
    from cdsp.datasets.lasa import load_lasa, resolve_shapes

    if isinstance(names, str):
        names = None if names.strip().lower() == "all" else [n for n in names.split(",") if n]
    return [Skill(shape, "position", tuple(load_lasa(shape)), f"LASA {shape}") for shape in resolve_shapes(names)]


def recording_skills(paths: Sequence[str | os.PathLike], *, align_goals: bool = False, **read_options: Any) -> list[Skill]:
    """One skill per path (see :func:`read_skills`); the first recording that cannot be used raises."""
    skills, failures = read_skills(paths, align_goals=align_goals, keep_going=False, **read_options)
    return skills


def read_skills(paths: Sequence[str | os.PathLike], *, align_goals: bool = False, keep_going: bool = True,
                **read_options: Any) -> tuple[list[Skill], list[dict[str, Any]]]:  # fmt: skip
    """One skill per path: a recording file (several demonstrations), a folder of recordings, or a ROS 2 bag folder.

    Args:
        paths: The skills' recordings; a skill is named after its file's stem or its folder.
        align_goals: Let each fit move the demonstrations onto their mean goal (checked here
            against the thresholds of ``read_options``), as ``cdsp fit --align-goals``.
        keep_going: A skill whose recordings are refused (unreadable, goals too far apart, ...)
            becomes a failure entry ``{"name", "source", "status": "failed", "error"}`` and the
            others are read; False raises instead.
        **read_options: Keyword arguments of :func:`cdsp.recordings.read_recordings`
            (``kind``, ``preprocessing``, ``columns``, ``clock``, ``max_goal_spread``, ...).

    Returns:
        ``(skills, failures)``.

    Raises:
        RecordingError: A path is missing or holds no recording (always), or, without
            ``keep_going``, a recording cannot be used.
    """
    from cdsp.exceptions import RecordingError
    from cdsp.recordings import read_recordings

    skills, failures = [], []
    located = []
    for raw in paths:  # every path exists and holds recordings, before any is read
        path = Path(raw)
        if not path.exists():
            raise RecordingError(f"no such file or folder: {path}", path=path)
        located.append((path, _recording_files(path)))
    for path, files in located:
        try:
            demos, report = read_recordings(files, align_goals=align_goals, move_goals=False, **read_options)
        except RecordingError as exc:
            if not keep_going:
                raise
            failures.append({"name": _name_of(path), "source": str(path), "status": "failed",
                             "error": f"{type(exc).__name__}: {exc}"})  # fmt: skip
            continue
        options = {"align_goals": True} if align_goals else {}
        if align_goals and read_options.get("max_goal_spread") is not None and report.kind != "orientation":
            options["max_goal_spread"] = read_options["max_goal_spread"]
        skills.append(Skill(_name_of(path), report.kind, tuple(demos), str(path), options))
    return skills, failures


def _recording_files(path: Path) -> list[Path]:
    """The files of a skill: the file itself, a ROS 2 bag folder itself, or the recordings in a folder."""
    from cdsp.exceptions import RecordingError

    if path.is_file() or (path / "metadata.yaml").exists():
        return [path]
    files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in (".csv", ".npy", ".npz", ".bag")
                   or (p.is_dir() and (p / "metadata.yaml").exists()))  # fmt: skip
    if not files:
        raise RecordingError(f"{path} holds no recording (.csv, .npy, .npz, .bag or ROS 2 bag folder)", path=path)
    return files


def _name_of(path: Path) -> str:
    name = path.stem if path.is_file() else path.name
    cleaned = re.sub(r"[^A-Za-z0-9._-]", "_", name).lstrip("._-")
    return cleaned or "skill"
