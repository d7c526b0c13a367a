"""qpik view: the data the page gets (exact against FK and the validator) and the page itself,
looked at in headless Chromium as a person would (screenshots at two times of the animation)."""

from __future__ import annotations

import base64
import json
import os
import re
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import qpik
from qpik.check import check_trajectory
from qpik.paths import home_configuration
from qpik.robot import Robot
from qpik.viewer import ViewHTML, view
from qpik.viewer.model import config_capsules, frames_of, link_model, robot_capsules
from qpik.viewer.page import sample_poses
from qpik.viewer.scene_file import SceneFileError, load_scene_obstacles
from qpik.viewer.timeline import limit_marks, runs, status_marks

CHROMIUM = "/usr/bin/chromium"
#: what tests/test_view.py and benchmarks/view_load.py pass to the system Chromium (root, no GPU)
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
#: a scene in the collision model's layout (qpik.Scene.load reads it where it exists)
SCENE = """
[[plane]]
normal = [0.0, 0.0, 1.0]
offset = 0.0
[[box]]
center = [0.55, 0.0, 0.1]
half_extents = [0.15, 0.25, 0.1]
rotation = [[0.955336489125606, -0.29552020666134, 0.0], [0.29552020666134, 0.955336489125606, 0.0], [0.0, 0.0, 1.0]]
[[sphere]]
center = [0.3, 0.4, 0.5]
radius = 0.06
[[capsule]]
p0 = [0.3, -0.4, 0.2]
p1 = [0.3, -0.4, 0.6]
radius = 0.04
"""
#: the other layouts the drawing reader accepts
SCENE_VARIANTS = """
[[planes]]
normal = [0, 0, 2]
offset = 0.0
[[boxes]]
center = [0.55, 0.0, 0.1]
size = [0.3, 0.5, 0.2]
rpy = [0, 0, 0.3]
[[obstacles]]
type = "sphere"
position = [0.3, 0.4, 0.5]
radius = 0.06
[[scene.capsules]]
a = [0.3, -0.4, 0.2]
b = [0.3, -0.4, 0.6]
radius = 0.04
"""


def smooth_motion(robot: Robot, duration: float, dt: float = 1e-3, amplitude: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """q_start and N commands: a quintic rest-to-rest blend from home (joint 1 swings ``amplitude`` rad)."""
    q0 = home_configuration(robot)
    s = np.arange(1, int(round(duration / dt)) + 1) * dt / duration
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return q0, q0 + np.outer(blend, amplitude * np.array([1.0, 0.3, 0.0, -0.4, 0.0, 0.3, 0.5]))


def f32(text: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype="<f4")


@pytest.fixture(scope="module")
def hand() -> Robot:
    return Robot.load("fr3", tool="hand")


# ------------------------------------------------------------------ the validator's per-tick ratios
def test_report_ratio_is_the_per_tick_ratio_behind_worst_ratio_and_mask(panda):
    q0, q = smooth_motion(panda, 0.6)  # fast enough to come near several limits
    report = check_trajectory(panda, q, q0)
    for c in report.conditions:
        ratio = report.ratio(c.name)
        assert ratio.shape == report.mask(c.name).shape
        assert ratio.max() == pytest.approx(c.worst_ratio, rel=0, abs=0)
        assert np.unravel_index(np.argmax(ratio), ratio.shape)[0] == c.worst_tick
    # independent: Panda's velocity bounds are constant, ratio = |dq| / dq_max
    dq = np.diff(np.vstack([q0, q]), axis=0) / 1e-3
    np.testing.assert_allclose(report.ratio("joint_velocity"), np.abs(dq) / panda.joint_limits.velocity_max, rtol=1e-12)
    with pytest.raises(KeyError, match="unknown condition"):
        report.ratio("nonsense")


# ------------------------------------------------------------------ timeline marks, exact to the tick
def test_runs():
    assert runs(np.array([], bool)) == []
    assert runs(np.array([1, 1, 0, 1, 0, 0, 1], bool)) == [(0, 1), (3, 3), (6, 6)]


def test_limit_marks_are_exactly_the_ticks_at_90_percent(panda):
    q0, q = smooth_motion(panda, 0.6)
    dt = 1e-3
    report = check_trajectory(panda, q, q0, dt=dt)
    marks = limit_marks(report)
    ratio = (np.abs(np.diff(np.vstack([q0, q]), axis=0)) / dt / panda.joint_limits.velocity_max).max(axis=1)
    for row, flags in (("near", (ratio >= 0.9) & (ratio < 1)), ("violated", ratio >= 1)):
        expected = [((k0 + 1) * dt, (k1 + 1) * dt) for k0, k1 in runs(flags)]
        got = [(m.t0, m.t1) for m in marks if m.label == "joint_velocity" and m.row == row]
        assert expected and np.allclose(sorted(got), expected, rtol=0, atol=1e-12)
    assert any(m.row == "violated" for m in marks) == (not report.ok or not report.recommended_ok)


def test_status_marks():
    statuses = ["tracking", "limited", "limited", "tracking", qpik.Status.UNREACHABLE, "limited"]
    marks = {(m.row, round(m.t0, 9), round(m.t1, 9)) for m in status_marks(statuses, 0.001)}
    assert marks == {("limited", 0.002, 0.003), ("limited", 0.006, 0.006), ("unreachable", 0.005, 0.005)}


# ------------------------------------------------------------------ the arm model
def test_link_model_capsules_join_the_frame_origins(hand):
    """Each capsule of frame i, moved by FK(frame i), ends at the next frame's origin, at any q."""
    capsules = link_model(hand)
    frames = ["base"] + frames_of(hand)
    rng = np.random.default_rng(3)
    jl = hand.joint_limits
    for q in rng.uniform(jl.position_min, jl.position_max, size=(5, 7)):
        pose = {"base": np.eye(4)} | {f: hand.kinematics.fk(q, f).copy() for f in frames[1:]}
        ends = [pose[c.frame] @ np.r_[c.p1, 1.0] for c in capsules if c.frame != "hand"]
        origins = [pose[f][:, 3] for f in frames[1:] if np.linalg.norm(np.linalg.solve(
            pose[frames[frames.index(f) - 1]], pose[f])[:3, 3]) > 1e-9]
        np.testing.assert_allclose(ends, origins, atol=1e-12)
    assert {c.frame for c in capsules} >= {"base", "link2", "link4", "link7", "flange", "hand"}


def without_collision_section(toml_text: str) -> str:
    """The config text with every [collision…] table removed (the shipped configs may have one)."""
    out, skip = [], False
    for line in toml_text.splitlines():
        header = re.match(r"^\s*\[\[?\s*([A-Za-z0-9_.-]+)\s*\]\]?\s*(#.*)?$", line)  # a table header line
        if header:
            skip = header.group(1).split(".")[0] == "collision"
        if not skip:
            out.append(line)
    return "\n".join(out) + "\n"


COLLISION = """
[collision]
pairs = [["link1", "link5"]]
[collision.frames.link7]
parent = "link7"
rpy = [0.0, 0.0, 0.7853981633974483]
[collision.frames.hand]
parent = "link8"
rpy = [0.0, 0.0, -0.7853981633974483]
[[collision.capsules]]
link = "link0"
xyz = [-0.075, 0.0, 0.06]
direction = "x"
length = 0.03
radius = 0.06
[[collision.capsules]]
link = "link5"
xyz = [0.0, 0.08, -0.13]
direction = "z"
length = 0.14
radius = 0.025
[[collision.capsules]]
link = "link7"
xyz = [0.06, 0.0, 0.082]
direction = "-x"
length = 0.01
radius = 0.03
[[collision.tools.hand]]
link = "hand"
xyz = [0.0, 0.0, 0.04]
direction = "y"
length = 0.1
radius = 0.04
"""


def test_config_capsule_table_is_used_when_present(tmp_path, fr3):
    """The [collision] layout of the self-collision model: capsules in the links' frames, the
    link7 and hand frames rotated from their parents, the hand's capsules only with the hand."""
    import tomllib

    plain = tmp_path / "plain.toml"
    plain.write_text(without_collision_section(Path(fr3.source).read_text()))
    assert robot_capsules(Robot.load(plain))[1] == "link model"
    shipped = "collision" in tomllib.loads(Path(fr3.source).read_text())
    assert robot_capsules(fr3)[1] == ("config" if shipped else "link model")
    toml = tmp_path / "caps.toml"
    toml.write_text(plain.read_text() + COLLISION)
    flange_robot, hand_robot = Robot.load(toml), Robot.load(toml, tool="hand")
    assert [c.frame for c in config_capsules(flange_robot)] == ["base", "link5", "link7"]
    caps = config_capsules(hand_robot)
    assert robot_capsules(hand_robot) == (caps, "config")
    assert [c.frame for c in caps] == ["base", "link5", "link7", "flange"]
    rz = lambda a: np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])  # noqa: E731
    expected = {  # (p0, p1) in the link's own frame (franka_description: xyz ± length/2 along the axis)
        "base": ([-0.09, 0, 0.06], [-0.06, 0, 0.06]), "link5": ([0, 0.08, -0.2], [0, 0.08, -0.06]),
        "link7": (rz(np.pi / 4) @ [0.055, 0, 0.082], rz(np.pi / 4) @ [0.065, 0, 0.082]),
        "flange": (rz(-np.pi / 4) @ [0, -0.05, 0.04], rz(-np.pi / 4) @ [0, 0.05, 0.04])}
    for c in caps:
        np.testing.assert_allclose(sorted([c.p0, c.p1]), sorted(map(tuple, expected[c.frame])), atol=1e-12)
    assert [c.radius for c in caps] == [0.06, 0.025, 0.03, 0.04]


# ------------------------------------------------------------------ scene files
def test_scene_reader(tmp_path):
    path = tmp_path / "scene.toml"
    for text in (SCENE, SCENE_VARIANTS):
        path.write_text(text)
        obstacles = {o["kind"]: o for o in load_scene_obstacles(path)}
        assert obstacles["plane"] == {"kind": "plane", "normal": [0.0, 0.0, 1.0], "offset": 0.0}
        assert obstacles["box"]["half_extents"] == pytest.approx([0.15, 0.25, 0.1])
        R = np.array(obstacles["box"]["rotation"])
        assert R @ [1, 0, 0] == pytest.approx([np.cos(0.3), np.sin(0.3), 0])
        assert obstacles["sphere"] == {"kind": "sphere", "center": [0.3, 0.4, 0.5], "radius": 0.06}
        assert obstacles["capsule"]["p1"] == [0.3, -0.4, 0.6]
    path.write_text("[[spheres]]\ncenter = [0, 0]\nradius = 1\n")
    with pytest.raises(SceneFileError, match=r"spheres\[0\]: malformed sphere"):
        load_scene_obstacles(path)
    with pytest.raises(SceneFileError, match="cannot read scene"):
        load_scene_obstacles(tmp_path / "missing.toml")


def test_scene_object_gives_the_same_obstacles_as_its_file(tmp_path):
    """A qpik.scene.Scene (the collision model's, where present) is drawn as its TOML is."""
    scene_module = pytest.importorskip("qpik.scene", reason="qpik.scene (the collision model) is not on this branch")
    from qpik.viewer.scene_file import scene_object_obstacles

    path = tmp_path / "scene.toml"
    path.write_text("[[plane]]\nnormal = [0, 0, 1]\noffset = -0.01\n[[box]]\ncenter = [0.5, 0.3, 0.075]\n"
                    "half_extents = [0.075, 0.05, 0.1]\n[[sphere]]\ncenter = [0.3, 0.4, 0.5]\nradius = 0.06\n"
                    "[[capsule]]\np0 = [0.3, -0.4, 0.2]\np1 = [0.3, -0.4, 0.6]\nradius = 0.04\n")
    mine, theirs = load_scene_obstacles(path), scene_object_obstacles(scene_module.Scene.load(path))
    assert [o["kind"] for o in theirs] == [o["kind"] for o in mine] == ["plane", "box", "sphere", "capsule"]
    for a, b in zip(mine, theirs):
        for key in a:
            assert np.allclose(a[key], b[key]) if key != "kind" else a[key] == b[key]


def test_scene_distances_are_marked_where_the_validator_has_them(tmp_path, fr3):
    """With the collision model's validator, a sphere the arm passes 5 mm from is marked
    (scene_collision ratio 1 − d / 0.1 m ≥ 0.9) exactly where the validator finds it near."""
    pytest.importorskip("qpik.scene", reason="qpik.scene (the collision model) is not on this branch")
    import inspect

    if "scene" not in inspect.signature(check_trajectory).parameters:
        pytest.skip("check_trajectory takes no scene on this branch")
    from qpik.scene import Scene

    q0, q = smooth_motion(fr3, 1.0)
    centre = fr3.fk(q[len(q) // 2])[:3, 3] + [0.0, 0.0, 0.3]
    probe = Scene.empty().add_sphere(centre, 0.05)
    # sphere distances shift exactly with the radius: grow it until the closest approach is 5 mm
    radius = 0.05 + float(np.min(probe.smallest_distance(fr3, q)[0])) - 0.005
    scene = Scene.empty().add_sphere(centre, radius)
    page = view(fr3, q, q0, scene=scene)
    report = check_trajectory(fr3, q, q0, scene=scene)
    d = json.loads(re.search(r'id="qpik-data">(.*?)</script>', page, re.S).group(1))
    got = sorted((m["t0"], m["t1"]) for m in d["marks"] if m["label"] == "scene_collision")
    expected = [((a + 1) * 1e-3, (b + 1) * 1e-3) for a, b in runs(report.ratio("scene_collision").max(axis=1) >= 0.9)]
    assert expected and np.allclose(got, expected, rtol=0, atol=1e-12)
    assert d["obstacles"] == [{"kind": "sphere", "center": pytest.approx(list(centre)), "radius": pytest.approx(radius)}]


# ------------------------------------------------------------------ the payload and the page
def test_poses_are_fk_at_the_nearest_tick(hand):
    q0, q = smooth_motion(hand, 0.5)
    q_all = np.vstack([q0, q])
    times, poses = sample_poses(hand, q_all, 1e-3, 60.0)
    assert times[0] == 0 and times[-1] == pytest.approx(0.5) and np.all(np.diff(times) > 0)
    for s in (0, 7, len(times) - 1):
        row = int(round(times[s] / 1e-3))
        for j, frame in enumerate(frames_of(hand)):
            T = hand.kinematics.fk(q_all[row], frame)
            np.testing.assert_allclose(poses[s, j, :3], T[:3, 3], atol=1e-12)
            x, y, z, w = poses[s, j, 3:]
            R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
            np.testing.assert_allclose(R, T[:3, :3], atol=1e-12)


def test_ten_seconds_at_1khz_is_compact_and_self_contained(hand):
    q0, q = smooth_motion(hand, 10.0)
    page = view(hand, q, q0, statuses=["tracking"] * len(q))
    assert isinstance(page, ViewHTML) and len(page.encode()) < 10e6
    assert not re.search(r"<(script|link|img|iframe)[^>]*\s(src|href)=", page), "the page must load nothing"
    assert not re.search(r"(https?:)?//[a-z0-9.-]+\.(com|org|net|io)/[^\s\"'*]*\.(js|css)", page)
    data = re.search(r'<script type="application/json" id="qpik-data">(.*?)</script>', page, re.S)
    d = json.loads(data.group(1))
    assert d["n_ticks"] == 10000 and d["duration"] == pytest.approx(10.0) and d["n_samples"] == 601
    assert len(f32(d["path"])) == 3 * 10001
    assert "<qpik view:" in repr(page) and 'iframe srcdoc="' in page._repr_html_()


def test_notebook_display(monkeypatch):
    import IPython.display

    shown = []
    monkeypatch.setattr(IPython.display, "display", shown.append)
    page = ViewHTML('<p class="x">"&"</p>')
    page.show()
    assert shown[0].data == page._repr_html_()
    assert 'srcdoc="&lt;p class=&quot;x&quot;&gt;&quot;&amp;&quot;&lt;/p&gt;"' in shown[0].data


def test_view_input_errors(hand):
    q0, q = smooth_motion(hand, 0.1)
    with pytest.raises(ValueError, match="N×7"):
        view(hand, q[:, :6], q0)
    with pytest.raises(ValueError, match="statuses has 3 entries for 100 commands"):
        view(hand, q, q0, statuses=["limited"] * 3)
    with pytest.raises(ValueError, match="start row"):
        view(hand, q[:1])
    assert qpik.view is view


def test_view_refuses_malformed_extras_with_a_clear_message(hand):
    """Targets, their times, segments, obstacles and q_start are checked where they enter:
    before, NaN segments raised json's "Out of range float values", a NaN or unsorted target
    time, NaN targets and an obstacle of an unknown kind went into the page, a q_start of 6
    raised numpy's reshape error, and fps=1e9 tried to allocate 41 GB of frames."""
    q0, q = smooth_motion(hand, 0.1)
    with pytest.raises(ValueError, match="targets are not finite at row 2"):
        view(hand, q, q0, targets=np.where(np.arange(5)[:, None] == 2, np.nan, 0.0) * np.ones((5, 3)))
    with pytest.raises(ValueError, match="M×3 positions or M×4×4 poses"):
        view(hand, q, q0, targets=np.zeros(5))
    with pytest.raises(ValueError, match="non-decreasing"):
        view(hand, q, q0, targets=np.zeros((3, 3)), target_times=[0.0, 0.2, 0.1])
    with pytest.raises(ValueError, match="non-decreasing"):
        view(hand, q, q0, targets=np.zeros((3, 3)), target_times=[0.0, np.nan, 0.1])
    with pytest.raises(ValueError, match="target_times given without targets"):
        view(hand, q, q0, target_times=[0.0])
    with pytest.raises(ValueError, match="segment 'a'"):
        view(hand, q, q0, segments=[("a", np.nan, 0.05)])
    with pytest.raises(ValueError, match="segment 'b'"):
        view(hand, q, q0, segments=[("b", 0.05, 0.01)])
    with pytest.raises(SceneFileError, match="obstacle 0"):
        view(hand, q, q0, scene=[{"kind": "blob"}])
    with pytest.raises(SceneFileError, match="obstacle 1: malformed sphere"):
        view(hand, q, q0, scene=[{"kind": "sphere", "center": [0.5, 0, 0.2], "radius": 0.1},
                                 {"kind": "sphere", "center": [0.5, 0, 0.2], "radius": -1}])
    with pytest.raises(ValueError, match="q_start must be 7 joint positions"):
        view(hand, q, q0[:6])
    page = view(hand, q, q0, fps=1e9)  # capped at one frame per tick
    data = json.loads(re.search(r'id="qpik-data">(.*?)</script>', page, re.S).group(1))
    assert data["n_samples"] == len(q) + 1


def test_cli_writes_the_page(tmp_path, fr3):
    from qpik.io import save_cartesian_path, save_joint_trajectory

    q0, q = smooth_motion(fr3, 0.5)
    traj = save_joint_trajectory(tmp_path / "t.npz", q0, q)
    targets = save_cartesian_path(tmp_path / "p.csv", np.arange(1, 6) * 0.1, [fr3.fk(x) for x in q[99::100]])
    (tmp_path / "s.txt").write_text("\n".join(["limited"] * 100 + ["tracking"] * 400))
    (tmp_path / "scene.toml").write_text(SCENE)
    out = tmp_path / "v.html"
    from qpik.cli import main

    assert main(["view", str(traj), "--targets", str(targets), "--statuses", str(tmp_path / "s.txt"),
                 "--scene", str(tmp_path / "scene.toml"), "--out", str(out)]) == 0
    text = out.read_text()
    assert '"row":"limited","label":"limited","t0":0.001,"t1":0.1' in text and '"kind":"box"' in text
    (tmp_path / "s.txt").write_text("limited\n")
    assert main(["view", str(traj), "--statuses", str(tmp_path / "s.txt"), "--out", str(out)]) == 2


# ------------------------------------------------------------------ in the browser
@pytest.fixture(scope="module")
def browser():
    """Headless system Chromium through playwright. Skipped only where Chromium is absent
    outside CI; under CI (CI=true) a missing Chromium fails (.ci/run installs it)."""
    if not Path(CHROMIUM).exists():
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(f"{CHROMIUM} is missing under CI (.ci/run installs the Debian package chromium)")
        pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        yield browser
        browser.close()


#: trajectory time advanced per second of frame clock over 12 frames (skipping the first two
#: after play and any frame where the animation wrapped to 0); the page's frame() runs before
#: this callback in each frame, so v.time is that frame's time
RATE_OVER_FRAMES = """new Promise((done) => {
  const v = window.qpikView; let n = 0, prev = null, sim = 0, clock = 0;
  function step(ts) {
    if (++n > 2) {
      if (prev !== null && v.time >= prev[1]) { sim += v.time - prev[1]; clock += (ts - prev[0]) / 1000; }
      prev = [ts, v.time];
    }
    if (n === 14) done(sim / clock); else requestAnimationFrame(step);
  }
  requestAnimationFrame(step);
})"""


def shot(page, t: float, arm: bool = True) -> np.ndarray:
    """RGB screenshot (H, W, 3) of the 3D view at time ``t`` (set through the URL hash, as a
    link would), once that frame is rendered."""
    page.evaluate(f"location.hash = 't={t}{'' if arm else '&arm=0'}'")
    page.wait_for_function(f"window.qpikView.renderedTime === {t} && window.qpikView.armShown === {str(arm).lower()}"
                           " && !window.qpikView.pending")
    png = page.locator("#view canvas").screenshot()
    return np.asarray(Image.open(BytesIO(png)).convert("RGB")).astype(int)


def test_page_draws_the_arm_and_animates_it(browser, hand, tmp_path):
    q0, q = smooth_motion(hand, 3.0, amplitude=1.2)
    statuses = ["limited" if 1.0 <= (k + 1) * 1e-3 < 1.4 else "tracking" for k in range(len(q))]
    (tmp_path / "scene.toml").write_text(SCENE)
    view(hand, q, q0, statuses=statuses, scene=tmp_path / "scene.toml", out=tmp_path / "view.html",
                targets=hand.kinematics.fk_many(q[::50], "hand")[0], target_times=np.arange(1, len(q) + 1, 50) * 1e-3)
    page = browser.new_page(viewport={"width": 800, "height": 600})
    errors: list[str] = []
    requests: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("request", lambda r: requests.append(r.url))
    page.goto(f"file://{tmp_path / 'view.html'}#t=0.5")
    page.wait_for_function("window.qpikView && window.qpikView.ready", timeout=20000)
    assert not errors
    assert [u.split("#")[0] for u in requests] == [(tmp_path / "view.html").as_uri()], "the page loads nothing else"
    shots, masks, flange = {}, {}, {}
    for t in (0.5, 2.5):
        shots[t] = shot(page, t)
        bare = shot(page, t, arm=False)
        assert page.evaluate("window.qpikView.time") == t and not page.evaluate("window.qpikView.playing")
        masks[t] = np.abs(shots[t] - bare).max(axis=2) > 12  # where the arm is drawn
        flange[t] = np.array(page.evaluate("window.qpikView.project('flange')"))
        # background elsewhere: away from the arm the two renders agree, the empty corner is the page background
        far = ~_dilate(masks[t], 4)
        assert np.abs(shots[t] - bare).max(axis=2)[far].max() <= 12
        assert (shots[t][5, -5] == [0xF3, 0xF4, 0xF6]).all()
        assert 0.01 < masks[t].mean() < 0.5, f"arm covers {masks[t].mean():.3%} of the view at t={t}"
        x, y = np.rint(flange[t]).astype(int)
        assert masks[t][y - 8:y + 9, x - 8:x + 9].any(), "the flange is drawn where FK puts it"
    moved = masks[0.5] ^ masks[2.5]
    assert moved.sum() > 0.3 * (masks[0.5] | masks[2.5]).sum(), "the arm moved between t = 0.5 s and t = 2.5 s"
    assert np.linalg.norm(flange[0.5] - flange[2.5]) > 30
    # the timeline shows the 'limited' span [1.0, 1.4] s under the slider, and only there
    strip = page.locator("#timeline").screenshot()
    img = np.asarray(Image.open(BytesIO(strip)).convert("RGB")).astype(int)
    box = page.evaluate("(() => { const c = document.getElementById('timeline').getBoundingClientRect(),"
                        " s = document.getElementById('scrub').getBoundingClientRect();"
                        " return [s.left - c.left + 7, s.width - 14]; })()")
    yellow = (np.abs(img - [0xE0, 0xB0, 0x00]).max(axis=2) < 40).any(axis=0)
    cols = np.flatnonzero(yellow)
    assert len(cols) and (cols.min() - box[0]) / box[1] * 3.0 == pytest.approx(1.0, abs=0.03)
    assert (cols.max() - box[0]) / box[1] * 3.0 == pytest.approx(1.4, abs=0.03)
    # the controls, used as a person would: the slider seeks, the button plays and pauses, and
    # the animation runs at real time times the chosen speed: trajectory seconds per second of
    # the page's frame clock (requestAnimationFrame timestamps, which drive the animation), so
    # exact however loaded the machine is; no wall-clock bound is asserted
    page.locator("#scrub").fill("2")
    page.wait_for_function("window.qpikView.renderedTime === 2 && !window.qpikView.playing")
    for speed in ("1", "0.25"):
        page.select_option("#speed", speed)
        page.locator("#scrub").fill("0.1")
        page.click("#play")
        page.wait_for_function("window.qpikView.playing")
        rate = page.evaluate(RATE_OVER_FRAMES)
        assert rate == pytest.approx(float(speed), rel=1e-6)
        page.click("#play")
        page.wait_for_function("!window.qpikView.playing")
    assert page.evaluate("window.qpikView.startedAt") is not None
    page.close()


def _dilate(mask: np.ndarray, r: int) -> np.ndarray:
    out = mask.copy()
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            out |= np.roll(np.roll(mask, dy, axis=0), dx, axis=1)
    return out


# ------------------------------------------------------------------ demo and optimize write view.html
def test_demo_writes_view_html_with_the_hostile_segments_marked(tmp_path):
    from qpik.demo import run_demo

    result = run_demo("fr3", duration=0.5, out=tmp_path, quiet=True)
    page = (tmp_path / "view.html").read_text()
    assert tmp_path / "view.html" in result.files and len(result.status_of_tick) == len(result.commands)
    d = json.loads(re.search(r'id="qpik-data">(.*?)</script>', page, re.S).group(1))
    segments = {m["label"]: (m["t0"], m["t1"]) for m in d["marks"] if m["row"] == "segment"}
    assert segments == {s.name: (s.start, s.end) for s in result.segments if not s.smooth}
    limited = [k for k, s in enumerate(result.status_of_tick) if s == "limited"]
    assert limited and any(m["row"] == "limited" and m["t0"] == pytest.approx((limited[0] + 1) * 1e-3)
                           for m in d["marks"])
    assert d["n_ticks"] == len(result.commands)


def test_optimize_view_writes_view_html_next_to_the_plot(tmp_path, fr3):
    from qpik.cli import main
    from qpik.io import save_cartesian_path
    from qpik.paths import home_pose

    times = np.linspace(0.0, 0.5, 11)
    poses = []
    for t in times:
        T = home_pose(fr3).copy()
        T[1, 3] += 0.02 * (1 - np.cos(2 * np.pi * t))
        poses.append(T)
    path = save_cartesian_path(tmp_path / "path.csv", times, poses)
    (tmp_path / "plots").mkdir()
    main(["optimize", str(path), "--out", str(tmp_path / "q.csv"), "--plot", str(tmp_path / "plots" / "q.png"),
          "--view", "--quiet"])
    page = (tmp_path / "plots" / "view.html").read_text()
    d = json.loads(re.search(r'id="qpik-data">(.*?)</script>', page, re.S).group(1))
    np.testing.assert_allclose(f32(d["targets"]).reshape(-1, 3), np.array(poses)[:, :3, 3], atol=1e-6)
    np.testing.assert_allclose(f32(d["target_times"]), times, atol=1e-6)
