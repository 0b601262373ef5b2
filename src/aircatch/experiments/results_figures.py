"""Figures of the results page: failure causes, capture times, and a sweep's success against
its parameters (a line with Wilson intervals for one, a heat map for a grid of two).  PNG files,
in the manner of :mod:`plots`; the same numbers draw the same file."""

from __future__ import annotations

import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from aircatch.experiments.campaign import CampaignSummary  # noqa: E402

DPI = 100
# Capture times of a mission run from tens of seconds to minutes: 5 s bins resolve a campaign's
# spread without leaving a 20-trial campaign's bins nearly empty.
CAPTURE_BIN_S = 5.0
# Smallest heat map (inches) that keeps a long parameter path readable under a 2 x 2 grid.
HEATMAP_MIN_IN = (6.0, 3.5)
# A heat map's cells carry their "k/n" up to this many columns; beyond, the numbers are unreadable.
MAX_ANNOTATED_COLUMNS = 12


def _save(fig: plt.Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def cause_bars(causes: dict[str, int], path: Path) -> Path:
    """Horizontal bars of the failure causes, the commonest on top."""
    items = sorted(causes.items(), key=lambda kv: (kv[1], kv[0]))
    fig, ax = plt.subplots(figsize=(6, 0.5 + 0.45 * len(items)))
    ax.barh([c for c, _ in items], [n for _, n in items], color="#c0504d")
    for i, (_, n) in enumerate(items):
        ax.text(n, i, f" {n}", va="center")
    ax.set_xlabel("failed trials")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlim(0, max(n for _, n in items) * 1.15)
    ax.grid(True, axis="x", alpha=0.3)
    return _save(fig, path)


def capture_histogram(times_s: list[float], path: Path) -> Path:
    """Histogram of the capture times (s) in CAPTURE_BIN_S bins, with the median marked."""
    t = np.asarray(times_s, dtype=float)
    edges = np.arange(math.floor(t.min() / CAPTURE_BIN_S) * CAPTURE_BIN_S,
                      t.max() + CAPTURE_BIN_S, CAPTURE_BIN_S)
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.hist(t, bins=edges, color="#4f81bd", edgecolor="white")
    median = float(np.median(t))
    ax.axvline(median, color="k", ls="--", lw=1, label=f"median {median:.1f} s")
    ax.set_xlabel("capture time (s, simulated)")
    ax.set_ylabel("trials")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _label(v: object) -> str:
    return str(v) if is_number(v) or isinstance(v, str) else json.dumps(v)


def success_line(values: list[object], summaries: list[CampaignSummary], param: str, path: Path) -> Path:
    """Success rate at each value of one swept parameter, with its Wilson 95 % interval."""
    numeric = all(is_number(v) for v in values)
    order = sorted(range(len(values)), key=lambda i: values[i]) if numeric else list(range(len(values)))
    x = [values[i] if numeric else k for k, i in enumerate(order)]
    rate = np.array([summaries[i].success_rate for i in order])
    lo = np.array([summaries[i].wilson95[0] for i in order])
    hi = np.array([summaries[i].wilson95[1] for i in order])
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.errorbar(x, 100 * rate, yerr=[100 * (rate - lo), 100 * (hi - rate)], fmt="o-", capsize=4,
                label="success (Wilson 95 %)")
    if not numeric:
        ax.set_xticks(x, [_label(values[i]) for i in order])
    ax.set_xlabel(param)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    return _save(fig, path)


def _levels(values: list[object]) -> list[object]:
    """The distinct values in order: sorted if numbers, else as first met."""
    seen: dict[str, object] = {}
    for v in values:
        seen.setdefault(json.dumps(v), v)
    levels = list(seen.values())
    return sorted(levels) if all(is_number(v) for v in levels) else levels


def is_grid(points: list[dict[str, object]]) -> bool:
    """Whether two-parameter points are the full grid of their values, each cell once."""
    a, b = list(points[0])
    cells = {(json.dumps(p[a]), json.dumps(p[b])) for p in points}
    return len(cells) == len(points) == len(_levels([p[a] for p in points])) * len(_levels([p[b] for p in points]))


def success_heatmap(points: list[dict[str, object]], summaries: list[CampaignSummary], path: Path) -> Path:
    """Success rate over a grid of two parameters, each cell marked with its successes/trials."""
    a, b = list(points[0])
    xs, ys = _levels([p[a] for p in points]), _levels([p[b] for p in points])
    xi = {json.dumps(v): i for i, v in enumerate(xs)}
    yi = {json.dumps(v): i for i, v in enumerate(ys)}
    rate = np.full((len(ys), len(xs)), np.nan)
    fig, ax = plt.subplots(figsize=(max(HEATMAP_MIN_IN[0], 2.5 + 0.9 * len(xs)),
                                    max(HEATMAP_MIN_IN[1], 1.5 + 0.7 * len(ys))))
    for p, s in zip(points, summaries):
        i, j = yi[json.dumps(p[b])], xi[json.dumps(p[a])]
        rate[i, j] = 100 * s.success_rate if s.trials else np.nan
        if len(xs) <= MAX_ANNOTATED_COLUMNS:
            ax.text(j, i, f"{s.successes}/{s.trials}", ha="center", va="center", fontsize=8,
                    color="white" if s.success_rate < 0.5 else "black")
    im = ax.imshow(rate, origin="lower", cmap="viridis", vmin=0, vmax=100, aspect="auto")
    ax.set_xticks(range(len(xs)), [_label(v) for v in xs])
    ax.set_yticks(range(len(ys)), [_label(v) for v in ys])
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    fig.colorbar(im, ax=ax, label="success (%)")
    return _save(fig, path)


def success_scatter(points: list[dict[str, object]], summaries: list[CampaignSummary], path: Path) -> Path:
    """Success rate at randomly drawn points of two numeric parameters, as coloured dots."""
    a, b = list(points[0])
    fig, ax = plt.subplots(figsize=(6, 4.5))
    sc = ax.scatter([p[a] for p in points], [p[b] for p in points],
                    c=[100 * s.success_rate for s in summaries], cmap="viridis", vmin=0, vmax=100,
                    edgecolors="k", linewidths=0.5)
    ax.set_xlabel(a)
    ax.set_ylabel(b)
    ax.grid(True, alpha=0.3)
    fig.colorbar(sc, ax=ax, label="success (%)")
    return _save(fig, path)
