"""What a finished batch looks like to a person: a text summary and a figure.

:func:`summary_text`: totals (accepted / rejected / bad files), one line per condition that
failed anywhere (files failing it, median and largest worst ratio over those files),
percentiles of the duration and of the solve time (optimize) or task time (check), and the
first bad files with their error. :func:`plot_summary`: a histogram of every condition's
worst ratio (value / limit per file, log scale, 1 = the limit), the duration distribution and
the solve / task time distribution.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

RATIO_PREFIX = "ratio_"


def _percentiles(x: "pd.Series") -> str:
    v = x.dropna().to_numpy(dtype=float)
    if not len(v):
        return "-"
    p50, p90 = np.percentile(v, [50, 90])
    return f"median {p50:.3g}, p90 {p90:.3g}, max {np.max(v):.3g} (n = {len(v)})"


def condition_counts(table: "pd.DataFrame") -> list[tuple[str, int, float, float]]:
    """(condition, files failing it, median and max worst ratio over those files), most frequent first."""
    out = []
    failing = table["failing"].fillna("")
    for col in [c for c in table.columns if c.startswith(RATIO_PREFIX)]:
        name = col[len(RATIO_PREFIX):]
        mask = failing.str.split(";").apply(lambda names, n=name: n in names)
        if mask.any():
            r = table.loc[mask, col].to_numpy(dtype=float)
            out.append((name, int(mask.sum()), float(np.median(r)), float(np.max(r))))
    return sorted(out, key=lambda x: (-x[1], x[0]))


def summary_text(table: "pd.DataFrame", kind: str, max_errors: int = 5) -> str:
    n = len(table)
    errors = table[table["error"].fillna("") != ""]
    ok = int((table["ok"] == True).sum())  # noqa: E712 (ok is True / False / None)
    rejected = n - ok - len(errors)
    resumed = int(table["resumed"].sum()) if "resumed" in table else 0
    verdict = "accepted" if kind == "check" else "ok (solved, accepted, within tolerance)"
    lines = [f"{n} files: {ok} {verdict}, {rejected} not, {len(errors)} bad files / errors"
             + (f"; {resumed} taken from earlier runs" if resumed else "")]
    if kind == "optimize":
        compliant = int(((table["ok"] == False) & (table["failing"].fillna("") == "")  # noqa: E712
                         & (table["error"].fillna("") == "")).sum())
        if compliant:
            lines.append(f"{compliant} not ok but accepted by the validator: off the path beyond the tolerance or "
                         "solver not converged (column 'message' says where and why)")
    counts = condition_counts(table)
    if counts:
        width = max(len(c[0]) for c in counts)
        lines.append(f"{'failing condition'.ljust(width)}  files  median ratio  max ratio")
        for name, files, med, mx in counts:
            lines.append(f"{name.ljust(width)}  {files:5d}  {med:12.4g}  {mx:9.4g}")
    lines.append(f"duration (s): {_percentiles(table['duration'])}")
    if kind == "optimize":
        lines.append(f"solve time (s): {_percentiles(table['solve_time'])}")
        lines.append(f"max position deviation (mm): {_percentiles(table['max_position_deviation'] * 1e3)}")
    lines.append(f"task time on the worker (s): {_percentiles(table['task_time'])}")
    for _, row in errors.head(max_errors).iterrows():
        lines.append(f"  {row['file']}: {row['error']}")
    if len(errors) > max_errors:
        lines.append(f"  … and {len(errors) - max_errors} more (see the summary file)")
    return "\n".join(lines)


def plot_summary(table: "pd.DataFrame", kind: str, path: str | Path) -> Path:
    """Write the figure to ``path`` (PNG): one small histogram per condition of the files'
    worst ratios (log scale, dashed line at 1 = the limit, red bars at or above it), then the
    duration and the solve / task time distributions. Returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    names = [col[len(RATIO_PREFIX):] for col in table.columns if col.startswith(RATIO_PREFIX)]
    ncols = 5
    nrows = max(1, math.ceil(len(names) / ncols))
    fig = plt.figure(figsize=(16, 2.2 * nrows + 3.2), layout="constrained")
    grid = fig.add_gridspec(nrows + 1, ncols, height_ratios=[1.0] * nrows + [1.5])
    finite = np.concatenate([table[RATIO_PREFIX + n].to_numpy(dtype=float) for n in names]) if names else np.ones(1)
    finite = finite[np.isfinite(finite) & (finite > 0)]
    lo = max(float(finite.min()) if len(finite) else 1e-3, 1e-4)
    hi = max(float(finite.max()) if len(finite) else 2.0, 2.0)
    bins = np.geomspace(lo, hi, 30)
    for k, name in enumerate(names):
        ax = fig.add_subplot(grid[k // ncols, k % ncols])
        v = table[RATIO_PREFIX + name].to_numpy(dtype=float)
        v = np.clip(v[~np.isnan(v)], lo, hi)  # inf (nonzero velocity against a zero bound) lands in the last bin
        ax.hist(v[v < 1.0], bins=bins, color="tab:blue")
        ax.hist(v[v >= 1.0], bins=bins, color="tab:red")
        ax.set_xscale("log")
        ax.axvline(1.0, color="k", ls="--", lw=0.8)
        ax.set_title(f"{name} ({int(np.sum(v >= 1.0))} ≥ 1)", fontsize=8)
        ax.tick_params(labelsize=7)
    b = fig.add_subplot(grid[nrows, 0:2])
    b.hist(table["duration"].dropna().to_numpy(dtype=float), bins=30)
    b.set_xlabel("duration (s)")
    b.set_ylabel("files")
    c = fig.add_subplot(grid[nrows, 2:4])
    times = table["solve_time"] if kind == "optimize" else table["task_time"]
    c.hist(times.dropna().to_numpy(dtype=float), bins=30)
    c.set_xlabel("solve time (s)" if kind == "optimize" else "task time on the worker (s)")
    ok = int((table["ok"] == True).sum())  # noqa: E712
    bad = int((table["error"].fillna("") != "").sum())
    fig.suptitle(f"qpik batch {kind}: {len(table)} files, {ok} ok, {bad} bad files — worst ratio (value / limit) "
                 f"per file and condition")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
