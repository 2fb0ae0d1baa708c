"""Figures of the orientation and pose benchmarks (matplotlib object API on Agg, as figures.py).

Every figure has a title, axis labels with units and a legend (or labelled ticks) naming each
series; every method has its own colour, line style and marker, the same in every figure.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cdsp.bench.figures import _save, _short

#: method -> (colour, line style, marker): distinct for every method of the pose benchmarks.
METHOD_STYLES: dict[str, tuple[str, str, str]] = {
    "cdsp": ("tab:blue", "-", "o"),
    "cdsp-uncoupled": ("tab:green", "-.", "s"),
    "cdsp-untimed": ("tab:purple", ":", "^"),
    "dmp": ("tab:orange", "--", "D"),
}
_SPARE_STYLES = (("tab:red", (0, (5, 1)), "v"), ("tab:brown", (0, (3, 1, 1, 1)), "P"), ("tab:pink", "-", "X"))
_COMPONENTS = ("w", "x", "y", "z")


def method_style(method: str, methods: Sequence[str] = ()) -> tuple[str, Any, str]:
    """(colour, line style, marker) of a method; one not in :data:`METHOD_STYLES` gets a spare one by its place in ``methods``."""
    if method in METHOD_STYLES:
        return METHOD_STYLES[method]
    others = [m for m in methods if m not in METHOD_STYLES]
    index = others.index(method) if method in others else 0
    return _SPARE_STYLES[index % len(_SPARE_STYLES)]


def _figure(width: float, height: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_quaternion_panels(data: Mapping[tuple[int, str], Mapping[str, Any]], path: str | os.PathLike) -> Path:
    """Quaternion components over time: demonstrations (grey) and each method's reproduction of demo 0.

    One column per motion, one row per component (dimensionless, unit quaternions); each
    method has its own colour and line style, named in one legend under the panels.

    Args:
        data: {(motion index, method): {"t", "q" (reproduction), "demos": [(t, q), ...]}}.
        path: PNG to write.
    """
    from matplotlib.lines import Line2D

    motions = sorted({index for index, _ in data})
    methods = list(dict.fromkeys(method for _, method in sorted(data, key=lambda key: key[0])))
    fig = _figure(3.2 * max(len(motions), 1), 8.0)
    axes = fig.subplots(4, max(len(motions), 1), squeeze=False, sharex="col")
    for column, index in enumerate(motions):
        entries = {method: entry for (i, method), entry in data.items() if i == index}
        demos = next(iter(entries.values()))["demos"]
        for row in range(4):
            ax = axes[row, column]
            for t, q in demos:
                ax.plot(t, q[:, row], color="0.7", lw=1.0)
            for rank, method in enumerate(methods):
                if method in entries:  # wider lines first, so that coinciding reproductions stay visible
                    colour, style, _ = method_style(method, methods)
                    ax.plot(entries[method]["t"], entries[method]["q"][:, row], color=colour, ls=style,
                            lw=_width(rank, len(methods)), zorder=2 + rank)  # fmt: skip
            ax.set_ylabel(f"q_{_COMPONENTS[row]} [-]")
            if row == 0:
                ax.set_title(f"motion_{index:02d}")
        axes[-1, column].set_xlabel("t [s]")
    handles = [Line2D([], [], color="0.7", lw=1.0, label="demonstrations")]
    for rank, method in enumerate(methods):
        colour, style, _ = method_style(method, methods)
        handles.append(Line2D([], [], color=colour, ls=style, lw=_width(rank, len(methods)), label=method))
    fig.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=9, frameon=False)
    fig.suptitle("orientation benchmark: unit quaternion components over time, the demonstrations (grey) and "
                 "each method's reproduction from demonstration 0's start")  # fmt: skip
    return _save(fig, path)


def _width(rank: int, n: int) -> float:
    """Line width of the ``rank``-th of ``n`` methods: from 3.0 down to 1.2."""
    return 3.0 - 1.8 * rank / max(n - 1, 1)


def plot_error_distributions(
    records: Sequence[Mapping[str, Any]],
    keys: Sequence[str],
    path: str | os.PathLike,
    unit: str = "rad",
    *,
    labels: Mapping[str, str] | None = None,
    ylabel: str = "",
    title: str = "",
) -> Path:
    """Box plots of per-motion errors, one panel per metric key, one box per method.

    Args:
        records: One record per (motion, method) with ``"method"`` and the ``keys``.
        keys: The record keys to plot, one panel each.
        path: PNG to write.
        unit: Unit of every key, shown on the y axes.
        labels: key -> panel title (default: the key with spaces).
        ylabel: The quantity on the y axes (default: the panel's title), before ``[unit]``.
        title: Figure title.
    """
    labels = dict(labels or {})
    methods = list(dict.fromkeys(r["method"] for r in records))
    fig = _figure(3.4 * len(keys), 4.4)
    axes = np.atleast_1d(fig.subplots(1, len(keys)))
    for ax, key in zip(axes, keys):
        values = [[r[key] for r in records if r["method"] == m and r.get(key) is not None] for m in methods]
        boxes = ax.boxplot(values, tick_labels=methods, patch_artist=True, medianprops={"color": "k"})
        for box, method in zip(boxes["boxes"], methods):
            box.set_facecolor(method_style(method, methods)[0])
            box.set_alpha(0.45)
        ax.tick_params(axis="x", labelrotation=30)  # long method names
        label = labels.get(key, key.replace("_", " "))
        ax.set_title(label, fontsize=9)
        ax.set_ylabel(f"{ylabel or label.replace(chr(10), ' ')} [{unit}]")
        ax.set_xlabel("method")
        ax.set_yscale("log")
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def plot_protocol_bars(
    records: Sequence[Mapping[str, Any]],
    quantities: Sequence[tuple[str, str, str]],
    path: str | os.PathLike,
    *,
    protocols: Mapping[str, str] | None = None,
    title: str = "",
) -> Path:
    """Grouped bars per task, one row per protocol and one column per quantity, one bar per method.

    Each protocol has its own row (the protocols are never pooled), each quantity its own
    unit on its y axis; every bar is labelled with its value, and one legend names the methods.

    Args:
        records: One record per (task, protocol, method) with ``"task"``, ``"protocol"``,
            ``"method"`` and the quantities' keys (failed records, with ``"error"``, are skipped).
        quantities: ``(key, name, unit)`` per column, e.g. ``("sea", "position SEA", "cm²")``.
        path: PNG to write.
        protocols: protocol -> row label (default: ``"protocol <name>"``), in row order;
            default: the protocols of ``records`` in order.
        title: Figure title.
    """
    from matplotlib.patches import Patch

    records = [r for r in records if "error" not in r]
    protocols = dict(protocols or {p: f"protocol {p}" for p in dict.fromkeys(r["protocol"] for r in records)})
    tasks = list(dict.fromkeys(r["task"] for r in records))
    methods = list(dict.fromkeys(r["method"] for r in records))
    by_key = {(r["task"], r["protocol"], r["method"]): r for r in records}
    fig = _figure(max(3.0, 1.35 * len(tasks) * max(len(methods), 1) / 2 + 1.2) * len(quantities), 3.0 * len(protocols) + 0.6)
    axes = fig.subplots(len(protocols), len(quantities), squeeze=False)
    width = 0.8 / max(len(methods), 1)
    for row, (protocol, row_label) in enumerate(protocols.items()):
        for column, (key, name, unit) in enumerate(quantities):
            ax = axes[row, column]
            for j, method in enumerate(methods):
                colour, _, _ = method_style(method, methods)
                xs = np.arange(len(tasks)) + (j - (len(methods) - 1) / 2) * width
                values = [_value(by_key.get((task, protocol, method)), key) for task in tasks]
                bars = ax.bar(xs, [0.0 if math.isnan(v) else v for v in values], width, color=colour)
                for bar, value in zip(bars, values):
                    ax.annotate("n/a" if math.isnan(value) else _short(value),
                                (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                                ha="center", va="bottom", fontsize=6)  # fmt: skip
            ax.set_xticks(range(len(tasks)), tasks)
            ax.set_title(f"{name}, {row_label}", fontsize=9)
            ax.set_ylabel(f"{name} [{unit}]")
            ax.set_xlabel("task")
            ax.margins(y=0.15)
    handles = [Patch(color=method_style(m, methods)[0], label=m) for m in methods]
    fig.legend(handles=handles, loc="outside lower center", ncol=max(len(handles), 1), frameon=False)
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def _value(record: Mapping[str, Any] | None, key: str) -> float:
    if record is None or record.get(key) is None:
        return math.nan
    value = float(record[key])
    return value if math.isfinite(value) else math.nan
