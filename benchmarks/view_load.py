"""qpik view: how big the HTML of a trajectory is and how long the page takes to start playing.

For each trajectory (FR3 + hand, 1 kHz): the time to build the page in Python (FK of the
display samples, the validator, encoding), the HTML size, and — in headless Chromium
(/usr/bin/chromium through playwright, software WebGL) — the time from navigation start to
the first animated frame, as the page measures it (``performance.now()`` when it renders its
first frame while playing) and as the driver sees it (wall time from ``goto`` until the page
reports that frame). Browser start-up is not included. Median, p90 and max of ``--repeats``
loads; nothing is asserted.

Trajectories: the 10 s quintic rest-to-rest move (smooth), a 10 s random jerky motion (a
random walk in jerk, uneven, with thousands of near-limit timeline marks), a 10 s motion
oscillating at 90–100 % of the velocity limits (near-limit), and a 60 s smooth move.

    python benchmarks/view_load.py [--quick] [--repeats N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.common import machine_info, print_machine, publish  # noqa: E402
from qpik.paths import home_configuration  # noqa: E402
from qpik.robot import Robot  # noqa: E402
from qpik.viewer import view  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
DT = 1e-3


def smooth(robot: Robot, duration: float) -> np.ndarray:
    q0 = home_configuration(robot)
    s = np.arange(0, int(round(duration / DT)) + 1) * DT / duration
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return q0 + np.outer(blend, [1.0, 0.3, 0.0, -0.4, 0.0, 0.3, 0.5])


def jerky(robot: Robot, duration: float, seed: int = 0) -> np.ndarray:
    """Random walk in jerk (±50 % of the jerk limit per tick), position clipped inside the limits."""
    rng = np.random.default_rng(seed)
    n = int(round(duration / DT))
    jerk = np.cumsum(rng.uniform(-0.5, 0.5, (n, 7)) * robot.joint_limits.jerk_max * 0.02, axis=0)
    acc = np.clip(np.cumsum(jerk * DT, axis=0), -robot.joint_limits.acceleration_max, robot.joint_limits.acceleration_max)
    vel = np.clip(np.cumsum(acc * DT, axis=0), -0.5 * robot.joint_limits.velocity_max, 0.5 * robot.joint_limits.velocity_max)
    q = home_configuration(robot) + np.cumsum(vel * DT, axis=0)
    jl = robot.safe_joint_limits
    return np.vstack([home_configuration(robot), np.clip(q, jl.position_min + 0.1, jl.position_max - 0.1)])


def near_limit(robot: Robot, duration: float) -> np.ndarray:
    """Each joint oscillates with a peak speed of 90–100 % of its velocity cap (1 Hz-ish)."""
    t = np.arange(0, int(round(duration / DT)) + 1) * DT
    w = 2 * np.pi * np.linspace(0.8, 1.2, 7)
    peak = np.linspace(0.9, 1.0, 7) * robot.joint_limits.velocity_max
    amp = np.minimum(peak / w, 0.8)
    return home_configuration(robot) + amp * (1 - np.cos(np.outer(t, w)))


def load_times(browser, html: Path, repeats: int) -> tuple[list[float], list[float]]:
    """(page's own ms from navigation start to the first playing frame, driver's wall ms) per load."""
    inside, outside = [], []
    for _ in range(repeats):
        page = browser.new_page(viewport={"width": 1000, "height": 650})
        start = time.perf_counter()
        page.goto(html.as_uri(), wait_until="commit")
        page.wait_for_function("window.qpikView && window.qpikView.startedAt !== null", polling="raf", timeout=60000)
        outside.append(1e3 * (time.perf_counter() - start))
        inside.append(float(page.evaluate("window.qpikView.startedAt")))
        page.close()
    return inside, outside


def stats(x: list[float]) -> tuple[float, float, float]:
    a = np.asarray(x)
    return float(np.median(a)), float(np.percentile(a, 90)), float(a.max())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the 10 s smooth move only, 3 loads")
    parser.add_argument("--repeats", type=int, default=7, help="page loads per trajectory (default 7)")
    args = parser.parse_args(argv)
    info = print_machine(machine_info())
    robot = Robot.load("fr3", tool="hand")
    cases = {"smooth 10 s": lambda: smooth(robot, 10.0), "jerky random 10 s": lambda: jerky(robot, 10.0),
             "near-limit 10 s": lambda: near_limit(robot, 10.0), "smooth 60 s": lambda: smooth(robot, 60.0)}
    if args.quick:
        cases = dict(list(cases.items())[:1])
    repeats = 3 if args.quick else args.repeats
    if not Path(CHROMIUM).exists():
        print(f"{CHROMIUM} is missing: only sizes and build times are measured (apt-get install chromium)")
    rows, results = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        built = {}
        for name, make in cases.items():
            q = make()
            start = time.perf_counter()
            page = view(robot, q[1:], q[0], dt=DT, title=name)
            build = time.perf_counter() - start
            path = Path(tmp) / f"{len(built)}.html"
            page.save(path)
            marks = page.count('"row":"near"') + page.count('"row":"violated"')
            built[name] = (path, build, len(page.encode()) / 1e6, marks, len(q) - 1)
        browser_times = {}
        if Path(CHROMIUM).exists():
            from playwright.sync_api import sync_playwright

            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
                for name, (path, *_rest) in built.items():
                    browser_times[name] = load_times(browser, path, repeats)
                browser.close()
        for name, (path, build, size, marks, ticks) in built.items():
            inside, outside = browser_times.get(name, ([float("nan")], [float("nan")]))
            si, so = stats(inside), stats(outside)
            results[name] = {"ticks": ticks, "build_s": build, "html_mb": size, "limit_marks": marks,
                             "first_frame_ms_page": inside, "first_frame_ms_driver": outside}
            rows.append([name, ticks, f"{size:.2f}", marks, f"{build:.2f}", *(f"{v:.0f}" for v in si),
                         *(f"{v:.0f}" for v in so)])
    return publish("view_load", "qpik view: HTML size and time to start playing in headless Chromium",
                   ["trajectory", "ticks", "HTML (MB)", "limit marks", "build (s)", "page p50 (ms)", "page p90",
                    "page max", "driver p50 (ms)", "driver p90", "driver max"], rows,
                   {"machine": info, "results": results}, info,
                   f"{repeats} loads each; page: performance.now() at the first frame rendered while playing "
                   "(from navigation start); driver: wall time goto → that frame; software WebGL (SwiftShader), "
                   "1000×650 viewport; the machine is shared, so times are noisy")


if __name__ == "__main__":
    sys.exit(main())
