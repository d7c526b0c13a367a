"""Run every benchmark, one after another, each in its own Python process (what ``make bench``
runs): tick latency, streaming peers, offline peers, the offline optimiser's scaling (when
``benchmarks/offline_scaling.py`` exists) and the tick-work counters against their baseline.

Prints each benchmark's tables as it goes, then the wall time of each and the total, and
collects the Markdown tables of all of them into ``bench-output/results.md`` (date and
machine on top) for the README. ``--quick`` passes ``--quick`` on for a short smoke run.

    python benchmarks/run_all.py [--quick]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, machine_line, output_dir, print_machine  # noqa: E402

HERE = Path(__file__).resolve().parent
#: script, its arguments for the full run, for --quick, and the Markdown file it writes.
#: offline_scaling.py (the offline optimiser's own scaling study) runs in full: both
#: robots, 1–16 s figure-eights and the 4 s line, 3 repeats (~4 min).
BENCHMARKS: list[tuple[str, list[str], list[str], str | None]] = [
    ("tick_latency.py", [], ["--quick"], "tick_latency.md"),
    ("peers.py", [], ["--quick"], "peers.md"),
    ("offline_peers.py", [], ["--quick"], "offline_peers.md"),
    ("offline_scaling.py", ["--robots", "fr3", "panda", "--durations", "1", "2", "4", "8", "16", "--lines", "4",
                            "--repeats", "3"],
     ["--robots", "fr3", "--durations", "1", "--repeats", "1"], None),
    ("step_response.py", [], ["--quick"], "step_response.md"),
    ("stream_vs_offline.py", [], ["--robots", "fr3", "--no-offline"], "stream_vs_offline.md"),
    ("fuzz.py", ["--ticks", "1000000"], ["--ticks", "20000"], "fuzz.md"),
    ("mink_qpik_limits.py", [], ["--quick"], "mink_qpik_limits.md"),
    ("tick_work.py", [], [], None),
    ("view_load.py", [], ["--quick"], "view_load.md"),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short smoke run of every benchmark")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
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
    return 0 if all(rc == 0 for _, _, rc in summary) else 1


if __name__ == "__main__":
    sys.exit(main())
