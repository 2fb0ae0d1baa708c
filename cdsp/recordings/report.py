"""What reading and preprocessing did to the recordings, step by step, for the user to check."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any


@dataclasses.dataclass
class RecordingReport:
    """What happened to one recording.

    Attributes:
        label: the recording's name (``file`` or ``file[i]`` for a stack).
        path: its file.
        source: how it was read (layout or topic, clock).
        n_read: samples read.
        n_kept: samples of the demonstration made from it.
        duration: its duration after preprocessing [s].
        steps: one sentence per preprocessing step that changed something or was checked.
    """

    label: str
    path: Path
    source: str
    n_read: int
    n_kept: int = 0
    duration: float = 0.0
    steps: list[str] = dataclasses.field(default_factory=list)

    def note(self, step: str) -> None:
        """Record a step."""
        self.steps.append(step)

    def lines(self) -> list[str]:
        """Human-readable lines: a summary, then one line per step."""
        head = f"{self.label}: {self.n_read} samples read ({self.source}) -> {self.n_kept} samples, {self.duration:.4g} s"
        return [head] + [f"  - {step}" for step in self.steps]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {
            "label": self.label, "path": str(self.path), "source": self.source, "n_read": self.n_read,
            "n_kept": self.n_kept, "duration_s": self.duration, "steps": list(self.steps),
        }


@dataclasses.dataclass
class ReadReport:
    """What happened to a set of recordings read together.

    Attributes:
        kind: ``"position"``, ``"orientation"`` or ``"pose"``: what the demonstrations are for.
        recordings: one report per recording, in order.
        goals: what the goal check found and did (spread, alignment).
    """

    kind: str
    recordings: list[RecordingReport] = dataclasses.field(default_factory=list)
    goals: list[str] = dataclasses.field(default_factory=list)

    def lines(self) -> list[str]:
        """Human-readable lines."""
        out = [line for report in self.recordings for line in report.lines()]
        return out + [f"goals: {line}" for line in self.goals]

    def __str__(self) -> str:
        return "\n".join(self.lines())

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form."""
        return {"kind": self.kind, "recordings": [r.to_dict() for r in self.recordings], "goals": list(self.goals)}
