"""Run every benchmark, one after another, each in its own Python process (what ``make bench``
runs): tick latency, streaming peers, offline peers, the offline optimiser's scaling (when
``benchmarks/offline_scaling.py`` exists) and the tick-work counters against their baseline.

Prints each benchmark's tables as it goes, then the wall time of each and the total, and
collects the Markdown tables of all of them into ``bench-output/results.md`` (date and
machine on top) and into ``benchmarks/results/YYYY-MM-DD.md`` (UTC date; ``-quick`` appended
for ``--quick``), which is committed: the README quotes figures from these files only. That
file also holds the machine (CPU, cores, OS, load, packages), an interruption probe of the
pinned core before the benchmarks and the wall time of each. ``--quick`` passes ``--quick`` on
for a short smoke run.

    python benchmarks/run_all.py [--quick]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import (interruption_line, interruption_probe, machine_info, machine_line,  # noqa: E402
                               output_dir, pin_core, pinned, print_machine)

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
#: script, its arguments for the full run, for --quick, and the Markdown file it writes.
#: offline_scaling.py (the offline optimiser's own scaling study) runs in full: both
#: robots, 1–16 s figure-eights, the 4 s line and the 3 s line past a box, 3 repeats (~5 min).
BENCHMARKS: list[tuple[str, list[str], list[str], str | None]] = [
    ("tick_latency.py", [], ["--quick"], "tick_latency.md"),
    ("peers.py", [], ["--quick"], "peers.md"),
    ("offline_peers.py", [], ["--quick"], "offline_peers.md"),
    ("offline_scaling.py", ["--robots", "fr3", "panda", "--durations", "1", "2", "4", "8", "16", "--lines", "4",
                            "--scene", "3", "--repeats", "3"],
     ["--robots", "fr3", "--durations", "1", "--repeats", "1"], None),
    ("step_response.py", [], ["--quick"], "step_response.md"),
    ("path_file_steps.py", [], ["--cases", "3"], "path_file_steps.md"),
    ("moving_jumps.py", [], ["--cases", "3"], "moving_jumps.md"),
    ("planning_ticks.py", [], ["--cases", "2", "--repeats", "1"], "planning_ticks.md"),
    ("shuttle_paths.py", [], ["--seeds", "2"], "shuttle_paths.md"),
    ("stream_vs_offline.py", [], ["--robots", "fr3", "--no-offline"], "stream_vs_offline.md"),
    ("random_lag.py", [], ["--robots", "fr3", "--seeds", "3"], "random_lag.md"),
    ("lag_spread.py", [], ["--robots", "fr3", "--starts", "2", "--preview-starts", "1"], "lag_spread.md"),
    ("preview_cost.py", [], ["--robots", "fr3", "--repeats", "1"], "preview_cost.md"),
    ("certified_work.py", [], ["--seeds", "3"], "certified_work.md"),
    ("fuzz.py", ["--ticks", "1000000"], ["--ticks", "20000"], "fuzz.md"),
    ("fuzz.py", ["--obstacles", "--ticks", "500000"], ["--obstacles", "--ticks", "20000"], "fuzz_obstacles.md"),
    ("stamped_fuzz.py", [], ["--streams", "45"], "stamped_fuzz.md"),
    ("mink_qpik_limits.py", [], ["--quick"], "mink_qpik_limits.md"),
    ("tick_work.py", [], [], None),
    ("view_load.py", [], ["--quick"], "view_load.md"),
    ("geometry_probes.py", [], ["--robots", "fr3", "--tools", "hand", "--no-mink"], "geometry_probes.md"),
    ("stamped_streams.py", [], ["--quick"], "stamped_streams.md"),
    ("batch_throughput.py", ["--count", "400", "--optimize-count", "12"],
     ["--count", "40", "--optimize-count", "2", "--skip-pool"], "batch_throughput.md"),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short smoke run of every benchmark")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    with pinned(pin_core()) as cores:
        probe = interruption_probe(1.0 if args.quick else 3.0)
    probe_line = f"core {min(cores)}: " + interruption_line(probe)
    print(probe_line)
    start = time.perf_counter()
    summary: list[tuple[str, float, int]] = []
    for script, full_args, quick_args, _ in BENCHMARKS:
        path = HERE / script
        if not path.exists():
            print(f"\n##### {script}: not present, skipped")
            continue
        extra = quick_args if args.quick else full_args
        print(f"\n##### python benchmarks/{script} {' '.join(extra)}", flush=True)
        cmd = [sys.executable, str(path), *extra]
        t0 = time.perf_counter()
        rc = subprocess.call(cmd, cwd=HERE.parent)
        summary.append((script, time.perf_counter() - t0, rc))
    total = time.perf_counter() - start
    print("\n##### summary")
    for script, seconds, rc in summary:
        print(f"{script:20s} {seconds:7.1f} s  {'ok' if rc == 0 else f'exit {rc}'}")
    print(f"{'total':20s} {total:7.1f} s ({total / 60:.1f} min){' [quick]' if args.quick else ''}")
    parts = [f"# qpik benchmarks\n\nMeasured {machine_line(info)}; `python benchmarks/run_all.py"
             f"{' --quick' if args.quick else ''}` took {total / 60:.1f} min."]
    for *_, md in BENCHMARKS:
        if md and (output_dir() / md).exists():
            parts.append((output_dir() / md).read_text())
    (output_dir() / "results.md").write_text("\n\n".join(parts) + "\n")
    print(f"wrote {output_dir().relative_to(HERE.parent) / 'results.md'}")
    write_results(info, probe_line, summary, total, parts[1:], args.quick)
    return 0 if all(rc == 0 for _, _, rc in summary) else 1


def write_results(info: dict, probe_line: str, summary: list[tuple[str, float, int]], total: float,
                  tables: list[str], quick: bool) -> Path:
    """benchmarks/results/YYYY-MM-DD[-quick].md: machine, probe, per-benchmark wall time, tables."""
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{info['date_utc'][:10]}{'-quick' if quick else ''}.md"
    load = ", ".join(f"{x:.2f}" for x in info["load_average_1_5_15min"])
    packages = ", ".join(f"{k} {v}" for k, v in info["packages"].items() if v)
    absent = ", ".join(k for k, v in info["packages"].items() if not v) or "none"
    lines = [f"# qpik benchmarks, {info['date_utc']}{' (--quick)' if quick else ''}", "",
             f"`python benchmarks/run_all.py{' --quick' if quick else ''}`{'' if quick else ' (what `make bench` runs)'}, "
             f"{total / 60:.1f} min.", "",
             f"- machine: {info['cpu']}, {info['logical_cores']} logical cores ({info['cores_available']} available), "
             f"{info['os']}, Python {info['python']}",
             f"- load average (1, 5, 15 min) at the start: {load}",
             f"- packages: {packages}; absent: {absent}",
             f"- {probe_line}", "",
             "| benchmark | wall (s) | exit |", "|---|---|---|",
             *(f"| {script} | {seconds:.1f} | {rc} |" for script, seconds, rc in summary), "", *tables]
    path.write_text("\n".join(lines).rstrip() + "\n")
    print(f"wrote {path.relative_to(HERE.parent)} (commit it with the README figures it backs)")
    return path


if __name__ == "__main__":
    sys.exit(main())
