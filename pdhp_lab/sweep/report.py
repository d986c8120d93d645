"""What a sweep's rows say: summary.csv (success with a 95 % Wilson interval, medians and
quartiles per cell) and figures (a heatmap per metric for 2 axes, a line with quartile bands for
1 axis, small multiples of heatmaps for 3 axes, scatter plots for random cells)."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from ..atomic import save_figure, write_atomic

__all__ = ["wilson", "summarise_cells", "write_summary_and_figures", "SUMMARY_METRICS", "FIGURE_METRICS"]

ITERATION_METRICS = ("phase1_iterations", "phase2_iterations")
SUMMARY_METRICS = ("min_clearance_m", "J_e", "path_length_m", "final_tracking_error_m") + ITERATION_METRICS
# (summary column, title, colour map, fixed range or None)
FIGURE_METRICS = (("success_rate", "success rate", "viridis", (0.0, 1.0)),
                  ("min_clearance_m_median", "min clearance, median [m]", "magma", None),
                  ("J_e_median", "J_e, median", "magma_r", None),
                  ("path_length_m_median", "path length, median [m]", "magma_r", None))


def wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The 95 % Wilson score interval of k successes in n trials ((0, 1) for n = 0)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the ends are exact at k = 0 and k = n (mid - half is 0, not 5.55e-17 of rounding)
    return 0.0 if k == 0 else max(0.0, mid - half), 1.0 if k == n else min(1.0, mid + half)


def summarise_cells(spec, rows: list[dict]) -> list[dict]:
    """One summary row per finished cell, in cell order."""
    axes = [a.name for a in spec.axes]
    by: dict[int, list[dict]] = {}
    for r in rows:
        by.setdefault(r["cell"], []).append(r)
    out = []
    for i in sorted(by):
        rs = by[i]
        ok = [r for r in rs if not r.get("error")]
        k = sum(1 for r in ok if r.get("success"))
        lo, hi = wilson(k, len(ok))
        s = {"cell": i, "method": rs[0]["method"], **{a: rs[0].get(a) for a in axes}, "runs": len(ok),
             "successes": k, "success_rate": k / len(ok) if ok else math.nan, "success_wilson_low": lo,
             "success_wilson_high": hi, "collisions": sum(1 for r in ok if r.get("collided")),
             "diverged": sum(1 for r in ok if r.get("diverged")),
             "errors": len(rs) - len(ok), "error": next((r["error"] for r in rs if r.get("error")), "")}
        # a diverged run's rollout says nothing of the method (runs.summarise, metrics.json): its
        # clearance, J_e, path and final error are left out; its iteration counts are kept
        live = [r for r in ok if not r.get("diverged")]
        for m in SUMMARY_METRICS:
            v = np.array([r[m] for r in (ok if m in ITERATION_METRICS else live)
                          if isinstance(r.get(m), (int, float)) and r[m] is not None
                          and math.isfinite(float(r[m]))], dtype=float)
            q = np.percentile(v, [25, 50, 75]) if len(v) else [math.nan] * 3
            s[f"{m}_q1"], s[f"{m}_median"], s[f"{m}_q3"] = (float(x) for x in q)
        out.append(s)
    return out


def _csv(rows: list[dict]) -> bytes:
    if not rows:
        return b""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        # (empty where there is no number, as in results.csv: not "nan")
        w.writerow({k: ("" if v is None or (isinstance(v, float) and not math.isfinite(v)) else
                        repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue().encode("utf-8")


def write_summary_and_figures(out: Path, run, figures: bool = True) -> list[str]:
    """summary.csv and figures/*.png of the rows so far; returns the figures' names."""
    summary = summarise_cells(run.spec, run.rows)
    write_atomic(out / "summary.csv", _csv(summary))
    if not figures or not summary:
        return []
    return draw_figures(out / "figures", run.spec, summary)


def draw_figures(folder: Path, spec, summary: list[dict]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    names = []
    axes = spec.axes
    for method in spec.methods:
        S = [s for s in summary if s["method"] == method]
        if not S:
            continue
        for key, title, cmap, rng in FIGURE_METRICS:
            fig = None
            if spec.cells.mode == "random":
                fig = _scatter(plt, spec, S, key, title, cmap, rng)
            elif len(axes) == 1:
                fig = _line(plt, spec, S, key, title)
            elif len(axes) == 2:
                fig, ax = plt.subplots(figsize=(6.4, 5.0))
                _heatmap(fig, ax, spec, S, key, f"{method} · {title}", cmap, rng)
            else:
                third = axes[2]
                k = len(third.values)
                cols = min(k, 4)
                rows = math.ceil(k / cols)
                fig, axs = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.6 * rows), squeeze=False)
                for j, v in enumerate(third.values):
                    _heatmap(fig, axs[j // cols][j % cols], spec, [s for s in S if s[third.name] == v], key,
                             f"{third.name} = {v:.4g}", cmap, rng or _range(S, key))
                for j in range(k, rows * cols):
                    axs[j // cols][j % cols].axis("off")
                fig.suptitle(f"{method}: {title}")
            if fig is None:
                continue
            name = f"{method}_{key}.png"
            fig.tight_layout()
            save_figure(fig, folder / name, dpi=90)
            plt.close(fig)
            names.append(name)
    return names


def _range(S, key):
    """The colour range: the 2nd to 98th percentile (one wild cell does not wash out the others;
    cells beyond it take the end colours and keep their printed value)."""
    v = np.array([s[key] for s in S], dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return 0.0, 1.0
    lo, hi = (float(x) for x in np.percentile(v, [2, 98]))
    return (lo, hi) if hi > lo else (lo - 0.5, hi + 0.5)


def _ticks(values):
    return [f"{v:.3g}" for v in values]


def _heatmap(fig, ax, spec, S, key, title, cmap, rng):
    a, b = spec.axes[0], spec.axes[1]
    Z = np.full((len(b.values), len(a.values)), np.nan)
    ia = {v: i for i, v in enumerate(a.values)}
    ib = {v: i for i, v in enumerate(b.values)}
    for s in S:
        Z[ib[s[b.name]], ia[s[a.name]]] = s[key]
    vmin, vmax = rng if rng is not None else _range(S, key)
    im = ax.imshow(Z, origin="lower", cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
    cm = im.get_cmap()
    ax.set_xticks(range(len(a.values)), _ticks(a.values), rotation=45, fontsize=8)
    ax.set_yticks(range(len(b.values)), _ticks(b.values), fontsize=8)
    ax.set_xlabel(a.name)
    ax.set_ylabel(b.name)
    ax.set_title(title, fontsize=10)
    if Z.size <= 144:
        for (i, j), z in np.ndenumerate(Z):
            if np.isfinite(z):
                r, g, b_, _ = cm(min(max((z - vmin) / (vmax - vmin + 1e-12), 0.0), 1.0))
                ax.text(j, i, f"{z:.2g}", ha="center", va="center", fontsize=7,
                        color="black" if 0.299 * r + 0.587 * g + 0.114 * b_ > 0.5 else "white")
    fig.colorbar(im, ax=ax, shrink=0.85)


def _line(plt, spec, S, key, title):
    a = spec.axes[0]
    S = sorted(S, key=lambda s: s[a.name])
    x = np.array([s[a.name] for s in S])
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    if key == "success_rate":
        y = np.array([s["success_rate"] for s in S])
        lo = np.array([s["success_wilson_low"] for s in S])
        hi = np.array([s["success_wilson_high"] for s in S])
        band = "95 % Wilson interval"
    else:
        m = key[:-len("_median")]
        y = np.array([s[key] for s in S])
        lo = np.array([s[f"{m}_q1"] for s in S])
        hi = np.array([s[f"{m}_q3"] for s in S])
        band = "quartiles"
    ax.fill_between(x, lo, hi, alpha=0.25, label=band)
    ax.plot(x, y, "o-", label="rate" if key == "success_rate" else "median")
    if a.kind == "logspace":
        ax.set_xscale("log")
    ax.set_xlabel(a.name)
    ax.set_title(f"{S[0]['method']} · {title}")
    ax.legend(fontsize=8)
    return fig


def _scatter(plt, spec, S, key, title, cmap, rng):
    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    a = spec.axes[0]
    x = np.array([s[a.name] for s in S])
    z = np.array([s[key] for s in S], dtype=float)
    if len(spec.axes) >= 2:
        b = spec.axes[1]
        y = np.array([s[b.name] for s in S])
        vmin, vmax = rng if rng is not None else _range(S, key)
        sc = ax.scatter(x, y, c=z, cmap=cmap, vmin=vmin, vmax=vmax, s=18)
        fig.colorbar(sc, ax=ax)
        ax.set_ylabel(b.name)
        if b.kind == "logspace":
            ax.set_yscale("log")
    else:
        ax.scatter(x, z, s=12)
        ax.set_ylabel(title)
    if a.kind == "logspace":
        ax.set_xscale("log")
    ax.set_xlabel(a.name)
    ax.set_title(title + (" (random cells)" if spec.cells.mode == "random" else ""))
    return fig
