"""Shared plumbing of the benchmarks: machine description, timing statistics, core pinning,
tables (plain text and Markdown) and result files under ``bench-output/``.

Timing convention: every per-tick figure is the wall time of one call that turns the target
of tick k into the command of tick k (``time.perf_counter_ns`` around the call), in µs.
Percentiles are numpy's linear-interpolation percentiles over all ticks of all repeats.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import importlib.metadata
import json
import os
import platform
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
OUTPUT_DIR = ROOT / "bench-output"
PACKAGES = ("qpik", "numpy", "scipy", "pin", "mink", "mujoco", "qpsolvers", "osqp", "daqp", "casadi",
            "pin-pink", "drake", "frankik", "toppra", "ruckig", "placo")


# ---------------------------------------------------------------------------- machine
def cpu_model() -> str:
    """CPU model name from /proc/cpuinfo (Linux), else platform.processor()."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def package_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info() -> dict[str, Any]:
    """CPU, core counts, OS, load average, Python and the versions of every package a
    benchmark may use."""
    return {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": cpu_model(),
        "logical_cores": os.cpu_count(),
        "cores_available": len(os.sched_getaffinity(0)),
        "os": f"{platform.system()} {platform.release()}",
        "load_average_1_5_15min": list(os.getloadavg()),
        "python": sys.version.split()[0],
        "packages": {name: package_version(name) for name in PACKAGES},
    }


def machine_line(info: dict[str, Any] | None = None) -> str:
    """One line naming date, CPU, cores and Python, for table captions."""
    info = info or machine_info()
    return (f"{info['date_utc']}, {info['cpu']}, {info['logical_cores']} logical cores, "
            f"Python {info['python']}")


def print_machine(info: dict[str, Any] | None = None) -> dict[str, Any]:
    info = info or machine_info()
    load = ", ".join(f"{x:.2f}" for x in info["load_average_1_5_15min"])
    print(f"machine: {machine_line(info)}; {info['os']}; load average {load} (other work on the cores "
          "shows up in the tails)")
    present = ", ".join(f"{k} {v}" for k, v in info["packages"].items() if v)
    absent = ", ".join(k for k, v in info["packages"].items() if not v)
    print(f"packages: {present}" + (f"; absent: {absent}" if absent else ""))
    return info


# ---------------------------------------------------------------------------- pinning
@contextlib.contextmanager
def pinned(core: int | None) -> Iterator[set[int]]:
    """Run the block with this process pinned to one core (``os.sched_setaffinity``), or on
    all cores it had when ``core`` is None. Restores the previous affinity afterwards."""
    before = os.sched_getaffinity(0)
    target = before if core is None else {core}
    os.sched_setaffinity(0, target)
    try:
        yield target
    finally:
        os.sched_setaffinity(0, before)


def pin_core() -> int:
    """The core the pinned runs use: the last available one (core 0 takes most interrupts)."""
    return max(os.sched_getaffinity(0))


def interruption_probe(seconds: float = 2.0, threshold_us: float = 20.0) -> dict[str, float]:
    """What the machine itself takes from a busy loop on the current core: a loop that only
    reads the clock (~0.1 µs per turn) records every gap longer than ``threshold_us``
    (preemption, interrupts, the hypervisor). Returned: gaps per second above 50 and 100 µs,
    the longest gap (µs), and the share of 1 ms windows that lost ≥ 50 µs / ≥ 100 µs in
    total — the floor under any 1 kHz loop's p99 on this machine."""
    clock = time.perf_counter_ns
    limit = int(threshold_us * 1e3)
    start = prev = clock()
    end = start + int(seconds * 1e9)
    gaps: list[tuple[int, int]] = []
    while prev < end:
        now = clock()
        if now - prev > limit:
            gaps.append((prev - start, now - prev))
        prev = now
    windows = np.zeros(int(np.ceil(seconds * 1e3)) + 1)
    for at, length in gaps:
        windows[min(at // 1_000_000, len(windows) - 1)] += length / 1e3
    lengths = np.array([g for _, g in gaps]) / 1e3
    return {"seconds": seconds, "gaps_over_50us_per_s": float(np.sum(lengths > 50) / seconds),
            "gaps_over_100us_per_s": float(np.sum(lengths > 100) / seconds),
            "longest_gap_us": float(lengths.max()) if lengths.size else 0.0,
            "windows_losing_50us": float(np.mean(windows >= 50)), "windows_losing_100us": float(np.mean(windows >= 100))}


def interruption_line(probe: dict[str, float]) -> str:
    return (f"interruption probe ({probe['seconds']:.0f} s busy loop on this core): "
            f"{probe['gaps_over_50us_per_s']:.0f} gaps > 50 µs per s, {probe['gaps_over_100us_per_s']:.0f} > 100 µs; "
            f"longest {probe['longest_gap_us']:.0f} µs; {100 * probe['windows_losing_50us']:.2f} % of 1 ms windows "
            f"lost ≥ 50 µs, {100 * probe['windows_losing_100us']:.2f} % lost ≥ 100 µs")


# ---------------------------------------------------------------------------- statistics
def latency_stats(seconds: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Per-tick latency figures in µs: median (= p50), p99, p99.9, max, mean; n ticks."""
    us = np.asarray(seconds, dtype=float) * 1e6
    if us.size == 0:
        return {"n": 0, "p50": float("nan"), "p99": float("nan"), "p99_9": float("nan"),
                "max": float("nan"), "mean": float("nan")}
    p50, p99, p999 = np.percentile(us, [50.0, 99.0, 99.9])
    return {"n": int(us.size), "p50": float(p50), "p99": float(p99), "p99_9": float(p999),
            "max": float(us.max()), "mean": float(us.mean())}


def median_and_range(values: Sequence[float]) -> dict[str, float]:
    """Median, min and max of repeated measurements (e.g. solve times of repeats)."""
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


# ---------------------------------------------------------------------------- tables
def _fmt(x: Any) -> str:
    if isinstance(x, float):
        if not np.isfinite(x):
            return "–" if np.isnan(x) else str(x)
        if x == 0.0:
            return "0"
        a = abs(x)
        if a >= 1e5 or a < 1e-3:
            return f"{x:.2e}"
        if a >= 100:
            return f"{x:.0f}"
        if a >= 10:
            return f"{x:.1f}"
        return f"{x:.3g}"
    return str(x)


def text_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[_fmt(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths))
    sep = "  ".join("-" * w for w in widths)
    body = ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in cells]
    return "\n".join([line, sep, *body])


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(_fmt(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return "\n".join(out)


def print_tables(title: str, headers: Sequence[str], rows: Sequence[Sequence[Any]], caption: str = "") -> str:
    """Print a table as text, then as Markdown (for the README); returns the Markdown."""
    print(f"\n== {title} ==")
    if caption:
        print(caption)
    print(text_table(headers, rows))
    md = f"**{title}**" + (f" ({caption})" if caption else "") + "\n\n" + markdown_table(headers, rows)
    print("\n<details><summary>Markdown</summary>\n\n" + md + "\n\n</details>")
    return md


# ---------------------------------------------------------------------------- output
def output_dir() -> Path:
    OUTPUT_DIR.mkdir(parents=True, exist_ok=True)
    return OUTPUT_DIR


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def write_json(name: str, data: dict[str, Any]) -> Path:
    """Write ``bench-output/<name>.json`` (NaN/inf become null) and return its path."""
    path = output_dir() / f"{name}.json"
    path.write_text(json.dumps(_jsonable(data), indent=1))
    print(f"wrote {path.relative_to(ROOT)}")
    return path


def write_markdown(name: str, sections: Sequence[str], info: dict[str, Any]) -> Path:
    """Write ``bench-output/<name>.md``: the machine line, then each Markdown table."""
    path = output_dir() / f"{name}.md"
    path.write_text(f"Measured {machine_line(info)}.\n\n" + "\n\n".join(sections) + "\n")
    print(f"wrote {path.relative_to(ROOT)}")
    return path


def publish(name: str, title: str, headers: Sequence[str], rows: Sequence[Sequence[Any]], data: dict[str, Any],
            info: dict[str, Any], caption: str = "") -> int:
    """The end of a one-table benchmark: print the table (text and Markdown), write
    ``bench-output/<name>.json`` (``data``) and ``.md`` (the machine line and the table);
    returns the exit status 0."""
    section = print_tables(title, headers, rows, caption)
    write_json(name, data)
    write_markdown(name, [section], info)
    return 0


def savefig(fig: Any, name: str) -> Path:
    path = output_dir() / f"{name}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    print(f"wrote {path.relative_to(ROOT)}")
    return path
