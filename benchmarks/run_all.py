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
#: script, whether it takes --quick, the Markdown file it writes (None: none)
BENCHMARKS: list[tuple[str, bool, str | None]] = [
    ("tick_latency.py", True, "tick_latency.md"),
    ("peers.py", True, "peers.md"),
    ("offline_peers.py", True, "offline_peers.md"),
    ("offline_scaling.py", True, None),
    ("tick_work.py", False, None),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="short smoke run of every benchmark")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    start = time.perf_counter()
    summary: list[tuple[str, float, int]] = []
    for script, takes_quick, _ in BENCHMARKS:
        path = HERE / script
        if not path.exists():
            print(f"\n##### {script}: not present, skipped")
            continue
        cmd = [sys.executable, str(path)] + (["--quick"] if args.quick and takes_quick else [])
        print(f"\n##### {' '.join(Path(c).name if i < 2 else c for i, c in enumerate(cmd))}", flush=True)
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
    for _, _, md in BENCHMARKS:
        if md and (output_dir() / md).exists():
            parts.append((output_dir() / md).read_text())
    (output_dir() / "results.md").write_text("\n\n".join(parts) + "\n")
    print(f"wrote {output_dir().relative_to(HERE.parent) / 'results.md'}")
    return 0 if all(rc == 0 for _, _, rc in summary) else 1


if __name__ == "__main__":
    sys.exit(main())
