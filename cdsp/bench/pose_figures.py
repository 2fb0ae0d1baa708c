"""Figures of the orientation and pose benchmarks (matplotlib object API on Agg, as figures.py)."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.bench.figures import _save

_COLOURS = {"cdsp": "tab:blue", "dmp": "tab:orange"}
_COMPONENTS = ("w", "x", "y", "z")


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_quaternion_panels(data: Mapping[tuple[int, str], Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """Quaternion components over time: demonstrations (grey) and each method's reproduction of demo 0.

    Args:
        data: {(motion index, method): {"t", "q" (reproduction), "demos": [(t, q), ...]}}.
        path: PNG to write.
    """
    motions = sorted({index for index, _ in data})
    fig = _figure(3.2 * max(len(motions), 1), 7.5)
    axes = fig.subplots(4, max(len(motions), 1), squeeze=False, sharex="col")
    for column, index in enumerate(motions):
        entries = {method: entry for (i, method), entry in data.items() if i == index}
        demos = next(iter(entries.values()))["demos"]
        for row in range(4):
            ax = axes[row, column]
            for t, q in demos:
                ax.plot(t, q[:, row], color="0.7", lw=1.0)
            for method, entry in sorted(entries.items()):
                ax.plot(entry["t"], entry["q"][:, row], color=_COLOURS.get(method, "k"), lw=1.4,
                        ls="-" if method == "cdsp" else "--", label=method)  # fmt: skip
            ax.set_ylabel(f"q_{_COMPONENTS[row]}")
            if row == 0:
                ax.set_title(f"motion_{index:02d}")
        axes[-1, column].set_xlabel("t [s]")
    if motions:
        axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle("demonstrations (grey) and reproductions from demonstration 0's start")
    return _save(fig, path)


def plot_error_distributions(records: Sequence[Mapping[str, Any]], keys: Sequence[str], path: str | os.PathLike, unit: str = "rad") -> Path:
    """Box plots of per-motion errors, one panel per metric key, one box per method."""
    methods = list(dict.fromkeys(r["method"] for r in records))
    fig = _figure(3.4 * len(keys), 4.0)
    axes = np.atleast_1d(fig.subplots(1, len(keys)))
    for ax, key in zip(axes, keys):
        values = [[r[key] for r in records if r["method"] == m and r.get(key) is not None] for m in methods]
        ax.boxplot(values, tick_labels=methods)
        ax.tick_params(axis="x", labelrotation=30)  # long method names
        ax.set_title(key.replace("_", " "))
        ax.set_ylabel(unit)
        ax.set_yscale("log")
    return _save(fig, path)
