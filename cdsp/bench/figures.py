"""Benchmark figures: a grid of motions per method, and a bar chart of the metrics.

Plots are drawn with matplotlib's object API on an Agg canvas (no pyplot, no global
state, no display needed). matplotlib is imported only when a figure is drawn, so the
benchmark workers never load it.

Every figure has a title, axis labels with their units and a legend when it shows more than
one series. :func:`redraw_figures` draws a finished run's figures again from what it stored
(``results.json`` and ``tasks/``) without re-running it (``benchmarks/redraw_figures.py``).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: Resolution of the saved figures [dots per inch].
DPI = 110

#: Number of grid points per axis at which the learned field is sampled for streamlines.
FIELD_RESOLUTION = 40

#: The demonstrations' bounding box is enlarged by this fraction of its size per side.
FIELD_MARGIN = 0.10


@dataclasses.dataclass(frozen=True)
class FieldSamples:
    """A learned 2-D velocity field sampled on a regular grid.

    Attributes:
        xs: Grid abscissae, shape (nx,).
        ys: Grid ordinates, shape (ny,).
        u: x-velocity, shape (ny, nx), row i at ``ys[i]``.
        v: y-velocity, shape (ny, nx).
    """

    xs: np.ndarray
    ys: np.ndarray
    u: np.ndarray
    v: np.ndarray


@dataclasses.dataclass(frozen=True)
class MotionPanel:
    """What one panel of a motion grid shows.

    Attributes:
        title: Panel title, e.g. the LASA shape name.
        demos: Demonstrated paths, one (n, 2) array each.
        reproductions: Reproduced paths, one (n, 2) array each (may be empty).
        goal: Goal, shape (2,).
        field: Learned field for the streamlines, or None.
        note: Short text under the title (e.g. "SEA 123"), or "".
        failed: The fit failed; the panel shows the demonstrations and ``note`` only.
        comparison: Another method's reproductions, drawn dashed beside ``reproductions`` (may be empty).
    """

    title: str
    demos: tuple[np.ndarray, ...]
    reproductions: tuple[np.ndarray, ...]
    goal: np.ndarray
    field: FieldSamples | None = None
    note: str = ""
    failed: bool = False
    comparison: tuple[np.ndarray, ...] = ()


@dataclasses.dataclass(frozen=True)
class DistancePanel:
    """The squared-distance diagnostic of one motion (state-dependent metrics).

    Attributes:
        title: Panel title.
        t: Times of each demonstration [s], one (n_i,) array each.
        euclidean: ``|x - x*|^2`` along each demonstration, one (n_i,) array each.
        generalised: ``V(x) = (x - x*)^T M(x) (x - x*)`` along each demonstration.
    """

    title: str
    t: tuple[np.ndarray, ...]
    euclidean: tuple[np.ndarray, ...]
    generalised: tuple[np.ndarray, ...]


def bounding_box(paths: Sequence[np.ndarray], margin: float = FIELD_MARGIN) -> np.ndarray:
    """Return the bounding box of 2-D paths enlarged by ``margin`` of its size per side.

    Args:
        paths: Arrays of shape (n_i, 2).
        margin: Fraction of the box's width (height) added left and right (below, above).

    Returns:
        ``[[xmin, xmax], [ymin, ymax]]``, shape (2, 2).
    """
    points = np.concatenate([np.asarray(p, dtype=float)[:, :2] for p in paths])
    low, high = points.min(axis=0), points.max(axis=0)
    size = np.maximum(high - low, 1e-9)
    return np.stack([low - margin * size, high + margin * size], axis=1)


def sample_field(
    primitive: Any, box: np.ndarray, resolution: int = FIELD_RESOLUTION
) -> FieldSamples:
    """Sample ``primitive.velocity`` on a regular grid over a 2-D box.

    Args:
        primitive: Object with ``velocity(x)`` mapping (n, 2) states to (n, 2) velocities.
        box: ``[[xmin, xmax], [ymin, ymax]]``.
        resolution: Grid points per axis.

    Returns:
        The :class:`FieldSamples`; non-finite velocities are set to zero.
    """
    xs = np.linspace(box[0, 0], box[0, 1], resolution)
    ys = np.linspace(box[1, 0], box[1, 1], resolution)
    grid_x, grid_y = np.meshgrid(xs, ys)
    states = np.column_stack([grid_x.ravel(), grid_y.ravel()])
    with np.errstate(all="ignore"):
        velocity = np.asarray(primitive.velocity(states), dtype=float)
    velocity = np.where(np.isfinite(velocity), velocity, 0.0)
    return FieldSamples(
        xs=xs,
        ys=ys,
        u=velocity[:, 0].reshape(grid_x.shape),
        v=velocity[:, 1].reshape(grid_x.shape),
    )


def plot_motion_grid(
    panels: Sequence[MotionPanel],
    path: str | os.PathLike,
    *,
    title: str = "",
    max_columns: int = 6,
    unit: str = "mm",
    labels: tuple[str, str] = ("reproductions", "comparison"),
) -> Path:
    """Draw one panel per motion (streamlines, demonstrations, reproductions) to a PNG.

    Thirty LASA motions give a 5 x 6 grid; fewer motions give a smaller one. Every panel's
    axes are labelled ``x [unit]`` and ``y [unit]``; one legend above the panels names the
    demonstrations, reproductions, starts, goal and learned field for all of them.

    Args:
        panels: The panels, in reading order.
        path: Output PNG file.
        title: Figure title.
        max_columns: Panels per row.
        unit: Unit of the positions (LASA: mm).
        labels: The legend's names of the reproductions and of the panels' comparison reproductions.

    Returns:
        The path written.
    """
    from matplotlib.lines import Line2D

    legend_height = 0.3  # [inch]
    fig, axes, top = _panel_grid(len(panels), max_columns, 2.3, 2.3, title, extra_top=legend_height)
    for ax, panel in zip(axes, panels):
        _draw_panel(ax, panel, unit)
    handles = [
        Line2D([], [], color="k", linewidth=0.7, alpha=0.6, label="demonstrations"),
        Line2D([], [], color="C3", linewidth=0.9, label=labels[0]),
        *([Line2D([], [], color="C0", linewidth=0.9, linestyle="--", label=labels[1])]
          if any(panel.comparison for panel in panels) else []),
        Line2D([], [], color="C3", marker="o", markersize=3, linestyle="none", label="reproduction starts"),
        Line2D([], [], color="C2", marker="*", markersize=7, linestyle="none", label="goal"),
        Line2D([], [], color="0.6", linewidth=0.5, label="learned field (streamlines)"),
    ]
    height = fig.get_figheight()
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, top + legend_height / height))  # fmt: skip
    fig.tight_layout(pad=0.4, h_pad=0.6, w_pad=0.4, rect=(0.0, 0.0, 1.0, top))
    return _save(fig, path)


def _panel_grid(n_panels: int, max_columns: int, width: float, height: float, title: str = "", title_size: float = 8,
                extra_top: float = 0.0):
    """An Agg figure with a grid of ``n_panels`` axes (spare ones hidden) [inches per panel],
    and room above them for ``title`` (one text line per line of the title) and ``extra_top``
    inches more (a legend).

    Returns:
        (figure, the used axes in reading order, the top of the panels as a figure fraction).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = max(n_panels, 1)
    columns = min(max_columns, n)
    rows = math.ceil(n / columns)
    title_height = (0.12 + 0.16 * (title.count("\n") + 1) if title else 0.0) + extra_top  # [inch]
    total_height = height * rows + title_height
    fig = Figure(figsize=(max(width * columns, 4.0), total_height), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, columns, squeeze=False).ravel()
    for ax in axes[n_panels:]:
        ax.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=title_size, y=0.995, va="top")
    return fig, axes[:n_panels], 1.0 - title_height / total_height


def plot_metric_bars(summary: Mapping[str, Mapping[str, Any]], path: str | os.PathLike, *, title: str = "") -> Path:
    """Draw bar charts of mean SEA, mean DTWD, mean vRMSE and median fit time per method.

    One panel per quantity, titled and with its unit on the y axis; one bar per method
    (named under it, the value above it).

    Args:
        summary: ``{method: {"sea", "dtwd", "vrmse", "median_fit_s", ...}}`` as in
            ``results.json``; missing or null values are drawn as absent bars.
        path: Output PNG file.
        title: Figure title (default: "LASA benchmark: means over the motions per method").

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    quantities = (
        ("sea", "mean SEA [mm²]"),
        ("dtwd", "mean DTWD [mm]"),
        ("vrmse", "mean vRMSE [mm/s]"),
        ("median_fit_s", "median fit time [s]"),
    )
    methods = list(summary)
    fig = Figure(figsize=(2.4 * len(quantities), 2.7), dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(quantities), squeeze=False)[0]
    colors = [f"C{i}" for i in range(len(methods))]
    for ax, (key, label) in zip(axes, quantities):
        values = [_number(summary[m].get(key)) for m in methods]
        heights = [0.0 if math.isnan(v) else v for v in values]
        bars = ax.bar(range(len(methods)), heights, color=colors)
        for bar, value in zip(bars, values):
            text = "n/a" if math.isnan(value) else _short(value)
            ax.annotate(
                text,
                (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                ha="center",
                va="bottom",
                fontsize=6,
            )
        ax.set_xticks(range(len(methods)), methods, fontsize=7)
        ax.set_title(label, fontsize=8)
        ax.set_ylabel(label, fontsize=7)
        ax.set_xlabel("method", fontsize=7)
        ax.tick_params(axis="y", labelsize=6)
        ax.margins(y=0.15)
    fig.suptitle(title or "LASA benchmark: means over the motions per method", fontsize=8)
    fig.tight_layout(pad=0.4)
    return _save(fig, path)


def plot_sea_per_motion(
    sea: Mapping[str, Mapping[str, float]], path: str | os.PathLike, *, title: str = "", unit: str = "mm²"
) -> Path:
    """Draw the SEA of every method (and anchor) per motion as grouped bars, on a log scale.

    Args:
        sea: ``{name: {motion: SEA}}`` in drawing order; a method missing a motion (or with a
            non-finite value there) has no bar for it. The motions are those of the first entry.
        path: Output PNG file.
        title: Figure title.
        unit: Unit of the SEA.

    Returns:
        The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = list(sea)
    motions = list(next(iter(sea.values()), {}))
    fig = Figure(figsize=(max(6.0, 0.42 * len(motions) + 1.5), 3.4), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    width = 0.8 / max(len(names), 1)
    for j, name in enumerate(names):
        values = [_number(sea[name].get(m)) for m in motions]
        xs = [i + (j - (len(names) - 1) / 2) * width for i in range(len(motions))]
        kept = [(x, v) for x, v in zip(xs, values) if math.isfinite(v) and v > 0]
        if kept:
            ax.bar([x for x, _ in kept], [v for _, v in kept], width=width, color=f"C{j}", label=name)
    ax.set_yscale("log")
    ax.set_xticks(range(len(motions)), motions, rotation=70, fontsize=6, ha="right")
    ax.set_ylabel(f"SEA [{unit}] (log scale)", fontsize=7)
    ax.set_xlabel("motion", fontsize=7)
    ax.tick_params(axis="y", which="both", labelsize=6)
    ax.legend(fontsize=6, ncol=min(len(names), 6), frameon=False, loc="upper center", bbox_to_anchor=(0.5, 1.13))
    if title:
        fig.suptitle(title, fontsize=8, y=0.995, va="top")
    fig.tight_layout(pad=0.4, rect=(0.0, 0.0, 1.0, 0.9))
    return _save(fig, path)


def plot_distance_grid(
    panels: Sequence[DistancePanel], path: str | os.PathLike, *, title: str = "", max_columns: int = 6
) -> Path:
    """One panel per motion: Euclidean and generalised squared distances over time, to a PNG.

    Each curve is divided by its value at the start, so that 1 is where the motion begins:
    a constant metric forces the generalised curve to fall monotonically; motions that swing
    away from the goal show a Euclidean curve that rises above 1 first.

    Args:
        panels: The panels, in reading order.
        path: Output PNG file.
        title: Figure title.
        max_columns: Panels per row.

    Returns:
        The path written.
    """
    from matplotlib.lines import Line2D

    legend_height = 0.25  # [inch]
    fig, axes, top = _panel_grid(len(panels), max_columns, 2.4, 2.0, title, title_size=7, extra_top=legend_height)
    for ax, panel in zip(axes, panels):
        for t, euclid, general in zip(panel.t, panel.euclidean, panel.generalised):
            ax.plot(t, euclid / max(euclid[0], 1e-300), color="0.55", linewidth=0.7)
            ax.plot(t, general / max(general[0], 1e-300), color="C0", linewidth=0.8)
        ax.axhline(1.0, color="k", linewidth=0.4, linestyle=":")
        ax.set_title(panel.title, fontsize=7, pad=2)
        ax.tick_params(labelsize=5)
        ax.set_xlabel("t [s]", fontsize=5, labelpad=1)
        ax.set_ylabel("distance² / start value [-]", fontsize=5, labelpad=1)
    handles = [
        Line2D([], [], color="0.55", linewidth=0.7, label="Euclidean |x - x*|²"),
        Line2D([], [], color="C0", linewidth=0.8, label="generalised V = e^T M(x) e"),
        Line2D([], [], color="k", linewidth=0.4, linestyle=":", label="start value (1)"),
    ]
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=7, frameon=False,
               bbox_to_anchor=(0.5, top + legend_height / fig.get_figheight()))  # fmt: skip
    fig.tight_layout(pad=0.4, h_pad=0.5, w_pad=0.4, rect=(0.0, 0.0, 1.0, top))
    return _save(fig, path)


def _draw_panel(ax: Any, panel: MotionPanel, unit: str = "mm") -> None:
    if panel.field is not None:
        field = panel.field
        speed = np.hypot(field.u, field.v)
        if np.any(speed > 0):
            ax.streamplot(
                field.xs,
                field.ys,
                field.u,
                field.v,
                density=0.7,
                color="0.6",
                linewidth=0.5,
                arrowsize=0.5,
            )
        ax.set_xlim(field.xs[0], field.xs[-1])
        ax.set_ylim(field.ys[0], field.ys[-1])
    else:
        box = bounding_box(panel.demos)
        ax.set_xlim(*box[0])
        ax.set_ylim(*box[1])
    for demo in panel.demos:
        ax.plot(demo[:, 0], demo[:, 1], color="k", linewidth=0.7, alpha=0.6)
    for repro in panel.comparison:
        finite = np.all(np.isfinite(repro), axis=1)
        ax.plot(repro[finite, 0], repro[finite, 1], color="C0", linewidth=0.9, linestyle="--")
    for repro in panel.reproductions:
        finite = np.all(np.isfinite(repro), axis=1)
        ax.plot(repro[finite, 0], repro[finite, 1], color="C3", linewidth=0.9)
        ax.plot(repro[0, 0], repro[0, 1], "o", color="C3", markersize=2)
    ax.plot(panel.goal[0], panel.goal[1], "*", color="C2", markersize=6)
    label = panel.title if not panel.note else f"{panel.title}\n{panel.note}"
    ax.set_title(label, fontsize=7, color="C3" if panel.failed else "k", pad=2)
    ax.tick_params(labelsize=5, length=2, pad=1)
    ax.locator_params(nbins=4)
    ax.set_xlabel(f"x [{unit}]", fontsize=6, labelpad=0)
    ax.set_ylabel(f"y [{unit}]", fontsize=6, labelpad=0)
    ax.set_aspect("equal", adjustable="box")


# --------------------------------------------------------------------------- redrawing


class StoredRun:
    """A finished benchmark run read back from its folder, read-only: what its figures need.

    It answers ``has``, ``record``, ``records`` and ``arrays`` as the run's
    :class:`~cdsp.bench.journal.Journal` did, from ``DIR/tasks/`` (only the task files of the
    run in ``DIR/tasks/run.json``), and holds ``DIR/results.json`` as ``document``. Unlike a
    journal it never writes, and it does not compare the run's identity with the current code:
    figures can be redrawn after the plotting code changed.

    Args:
        folder: The run's output folder (``--out DIR`` of the benchmark).

    Raises:
        ParameterError: No readable ``results.json`` or ``tasks/run.json`` in ``folder``.
    """

    def __init__(self, folder: str | os.PathLike) -> None:
        import json

        from cdsp.bench.journal import read_records
        from cdsp.exceptions import ParameterError

        self.folder = Path(folder)
        self.tasks_dir = self.folder / "tasks"
        try:
            self.document = json.loads((self.folder / "results.json").read_text(encoding="utf-8"))
            manifest = json.loads((self.tasks_dir / "run.json").read_text(encoding="utf-8"))
            self.identity, self.digest = manifest["identity"], manifest["digest"]
            self.task_ids = list(manifest["tasks"])
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ParameterError(f"{self.folder} holds no finished benchmark run to redraw "
                                 f"(results.json and tasks/run.json): {exc}") from exc  # fmt: skip
        self.benchmark = str(self.identity.get("benchmark"))
        self.settings = dict(self.identity.get("settings") or {})
        self._records = read_records(self.tasks_dir, self.task_ids, self.digest)

    @property
    def complete(self) -> bool:
        """Whether the run finished (``results.json`` says so and every task file is there)."""
        return bool(self.document.get("complete")) and len(self._records) == len(self.task_ids)

    def has(self, task_id: str) -> bool:
        """Whether the task's record is stored."""
        return task_id in self._records

    def record(self, task_id: str) -> dict[str, Any]:
        """A stored task's record."""
        return self._records[task_id]

    def records(self) -> list[dict[str, Any]]:
        """The stored records, in the run's task order."""
        return [self._records[t] for t in self.task_ids if t in self._records]

    def arrays(self, task_id: str) -> dict[str, np.ndarray] | None:
        """A stored task's figure data, or None if it has none."""
        from cdsp.bench.journal import read_arrays

        return read_arrays(self.tasks_dir, task_id)


def redraw_figures(folder: str | os.PathLike, out_dir: str | os.PathLike | None = None) -> list[Path]:
    """Draw a finished run's figures again from its ``results.json`` and ``tasks/``, without re-running it.

    Reads only; nothing of the run changes (its ``results.json`` and task files stay as they
    are). The benchmark (lasa, orientation, robottasks, intent) is read from ``tasks/run.json``.

    Args:
        folder: The run's output folder.
        out_dir: Where to write the figures (created if missing); default ``folder``, where the
            benchmark wrote them.

    Returns:
        The figures written.

    Raises:
        ParameterError: ``folder`` holds no run, an unfinished run, or one of an unknown benchmark.
    """
    import importlib

    from cdsp.exceptions import ParameterError

    run = StoredRun(folder)
    if not run.complete:
        raise ParameterError(f"the run in {run.folder} is not complete ({len(run.records())} of "
                             f"{len(run.task_ids)} tasks): finish it with --resume first")  # fmt: skip
    suites = {"lasa": "cdsp.bench.lasa", "orientation": "cdsp.bench.orientation",
              "robottasks": "cdsp.bench.robottasks", "intent": "cdsp.bench.intent"}  # fmt: skip
    if run.benchmark not in suites:
        raise ParameterError(f"cannot redraw a {run.benchmark!r} run: expected one of {sorted(suites)}")
    out = Path(out_dir) if out_dir is not None else run.folder
    out.mkdir(parents=True, exist_ok=True)
    return importlib.import_module(suites[run.benchmark]).redraw(run, out)


def _short(value: float) -> str:
    """A bar label: no exponent for values a benchmark produces (0.0123, 4.56, 789)."""
    if abs(value) >= 100:
        return f"{value:.0f}"
    if abs(value) >= 1:
        return f"{value:.2f}"
    return f"{value:.3g}"


def _number(value: Any) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number if math.isfinite(number) else math.nan


def _save(fig: Any, path: str | os.PathLike) -> Path:
    """Save the PNG atomically (no half-written file, :func:`cdsp.io.replacing`)."""
    from cdsp.io import replacing

    with replacing(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=DPI)
    return Path(path)
