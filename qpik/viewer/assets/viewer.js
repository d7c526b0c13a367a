// qpik view: animate the arm of one joint trajectory (data in #qpik-data, see qpik/viewer/page.py).
// URL hash options: #t=1.5 (start paused at 1.5 s), speed=0.5, play=1 (play from t), arm=0 (hide the arm).
(function () {
  "use strict";
  const THREE = MeshCat.THREE;
  const D = JSON.parse(document.getElementById("qpik-data").textContent);
  const BACKGROUND = 0xf3f4f6;
  const COLORS = { target: 0x8c8c8c, path: 0x1f77b4, marker: 0x2ca02c, obstacle: 0xc8773a };
  const ROWS = [  // timeline rows, top to bottom
    ["violated", "#d62728", "violated (>= 100 %)"], ["near", "#ff7f0e", "near a limit (>= 90 %)"],
    ["limited", "#e0b000", "limited"], ["unreachable", "#9467bd", "unreachable"],
    ["fallback", "#8c564b", "fallback"], ["invalid_target", "#7f7f7f", "invalid target"],
    ["segment", "#17becf", "segment"]];

  function f32(text) {
    const bin = atob(text), bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Float32Array(bytes.buffer);
  }
  function parseHash() {
    const p = new URLSearchParams(location.hash.replace(/^#/, ""));
    const num = (k) => (p.has(k) && isFinite(parseFloat(p.get(k))) ? parseFloat(p.get(k)) : undefined);
    return { t: num("t"), speed: num("speed"), play: p.get("play") === "1", arm: p.get("arm") !== "0" };
  }

  const times = f32(D.sample_times), poses = f32(D.poses), nFrames = D.frames.length;
  const duration = D.duration;
  const opts = parseHash();

  // ---------------------------------------------------------------- renderer, scene, camera
  const host = document.getElementById("view");
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  host.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(BACKGROUND);
  const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 100);
  camera.up.set(0, 0, 1);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x6a7280, 0.7));
  const sun = new THREE.DirectionalLight(0xffffff, 0.7);
  sun.position.set(2, -3, 4);
  scene.add(sun);
  const grid = new THREE.GridHelper(2, 20, 0xb8bcc4, 0xd8dbe0);
  grid.rotation.x = Math.PI / 2;
  grid.position.z = -0.0005;
  scene.add(grid);
  scene.add(new THREE.AxesHelper(0.15));

  // ---------------------------------------------------------------- shapes
  const unitSphere = new THREE.SphereGeometry(1, 24, 16);
  const unitCylinder = new THREE.CylinderGeometry(1, 1, 1, 24, 1, true);
  const Y = new THREE.Vector3(0, 1, 0);
  function capsule(p0, p1, r, material) {
    const g = new THREE.Group(), a = new THREE.Vector3(...p0), b = new THREE.Vector3(...p1);
    for (const end of [a, b]) {
      const s = new THREE.Mesh(unitSphere, material);
      s.position.copy(end); s.scale.setScalar(r); g.add(s);
    }
    const len = a.distanceTo(b);
    if (len > 1e-9) {
      const c = new THREE.Mesh(unitCylinder, material);
      c.position.copy(a).add(b).multiplyScalar(0.5);
      c.quaternion.setFromUnitVectors(Y, b.clone().sub(a).normalize());
      c.scale.set(r, len, r); g.add(c);
    }
    return g;
  }
  function line(points, color, dashed) {
    const geom = new THREE.BufferGeometry();
    geom.setAttribute("position", new THREE.BufferAttribute(points, 3));
    const mat = dashed ? new THREE.LineDashedMaterial({ color, dashSize: 0.01, gapSize: 0.008 })
                       : new THREE.LineBasicMaterial({ color });
    const l = new THREE.Line(geom, mat);
    if (dashed) l.computeLineDistances();
    return l;
  }

  // ---------------------------------------------------------------- the arm
  const arm = new THREE.Group();
  scene.add(arm);
  const base = new THREE.Group();
  arm.add(base);
  const frameGroups = D.frames.map(() => { const g = new THREE.Group(); arm.add(g); return g; });
  const armMaterials = [new THREE.MeshLambertMaterial({ color: 0xdcdfe4 }), new THREE.MeshLambertMaterial({ color: 0x9aa3ad })];
  D.capsules.forEach((c, i) => {
    const parent = c.frame === "base" ? base : frameGroups[D.frames.indexOf(c.frame)];
    if (parent) parent.add(capsule(c.p0, c.p1, c.radius, armMaterials[i % 2]));
  });
  arm.visible = opts.arm;

  // ---------------------------------------------------------------- paths, target, obstacles
  const path = f32(D.path), pathTimes = f32(D.path_times);
  scene.add(line(path, COLORS.path, false));
  const targets = D.targets ? f32(D.targets) : null;
  const targetTimes = D.target_times ? f32(D.target_times) : null;
  if (targets) scene.add(line(targets, COLORS.target, true));
  const marker = new THREE.Mesh(unitSphere, new THREE.MeshLambertMaterial({ color: COLORS.marker }));
  marker.scale.setScalar(0.015);
  marker.visible = !!(targets && targetTimes);
  scene.add(marker);
  const obstacleMaterial = new THREE.MeshLambertMaterial({ color: COLORS.obstacle, transparent: true, opacity: 0.5,
                                                           side: THREE.DoubleSide, depthWrite: false });
  const bounds = new THREE.Box3(new THREE.Vector3(-0.3, -0.3, 0), new THREE.Vector3(0.3, 0.3, 0.9));
  for (const o of D.obstacles) {
    let mesh;
    if (o.kind === "plane") {
      mesh = new THREE.Mesh(new THREE.PlaneGeometry(2, 2), obstacleMaterial.clone());
      mesh.material.opacity = 0.18;
      const n = new THREE.Vector3(...o.normal);
      mesh.quaternion.setFromUnitVectors(new THREE.Vector3(0, 0, 1), n);
      mesh.position.copy(n.multiplyScalar(o.offset));
    } else if (o.kind === "box") {
      mesh = new THREE.Mesh(new THREE.BoxGeometry(2 * o.half_extents[0], 2 * o.half_extents[1], 2 * o.half_extents[2]),
                            obstacleMaterial);
      const R = o.rotation, m = new THREE.Matrix4();
      m.set(R[0][0], R[0][1], R[0][2], o.center[0], R[1][0], R[1][1], R[1][2], o.center[1],
            R[2][0], R[2][1], R[2][2], o.center[2], 0, 0, 0, 1);
      mesh.applyMatrix4(m);
    } else if (o.kind === "sphere") {
      mesh = new THREE.Mesh(unitSphere, obstacleMaterial);
      mesh.position.set(...o.center); mesh.scale.setScalar(o.radius);
    } else if (o.kind === "capsule") {
      mesh = capsule(o.p0, o.p1, o.radius, obstacleMaterial);
    } else continue;
    scene.add(mesh);
    if (o.kind !== "plane") bounds.expandByObject(mesh);
  }
  for (let i = 0; i < path.length; i += 3) bounds.expandByPoint(new THREE.Vector3(path[i], path[i + 1], path[i + 2]));

  // ---------------------------------------------------------------- camera: orbit around the scene's centre
  // looking at the centre of the base, the paths and the obstacles from front right, far enough for all of it
  const orbit = { target: bounds.getCenter(new THREE.Vector3()).add(new THREE.Vector3(0, 0, -0.05)), az: -0.95, el: 0.38,
                  radius: 0.5 * bounds.getSize(new THREE.Vector3()).length() / Math.sin(THREE.MathUtils.degToRad(20)) * 1.15 };
  function placeCamera() {
    const c = Math.cos(orbit.el);
    camera.position.set(orbit.target.x + orbit.radius * c * Math.cos(orbit.az),
                        orbit.target.y + orbit.radius * c * Math.sin(orbit.az),
                        orbit.target.z + orbit.radius * Math.sin(orbit.el));
    camera.lookAt(orbit.target);
    dirty = true;
  }
  let drag = null;
  renderer.domElement.addEventListener("pointerdown", (e) => {
    drag = { x: e.clientX, y: e.clientY, pan: e.button !== 0 || e.shiftKey };
    renderer.domElement.setPointerCapture(e.pointerId);
  });
  renderer.domElement.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.pan) {
      const s = orbit.radius / host.clientHeight;
      const right = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 0);
      const up = new THREE.Vector3().setFromMatrixColumn(camera.matrixWorld, 1);
      orbit.target.addScaledVector(right, -dx * s).addScaledVector(up, dy * s);
    } else {
      orbit.az -= dx * 0.008;
      orbit.el = Math.max(-1.5, Math.min(1.5, orbit.el + dy * 0.008));
    }
    placeCamera();
  });
  renderer.domElement.addEventListener("pointerup", () => { drag = null; });
  renderer.domElement.addEventListener("contextmenu", (e) => e.preventDefault());
  renderer.domElement.addEventListener("wheel", (e) => {
    e.preventDefault();
    orbit.radius *= Math.exp(e.deltaY * 0.001);
    placeCamera();
  }, { passive: false });

  // ---------------------------------------------------------------- time
  function bracket(ts, t) {  // i with ts[i] <= t < ts[i+1] (clamped), and the fraction
    let lo = 0, hi = ts.length - 1;
    if (t <= ts[0] || hi === 0) return [0, 0];
    if (t >= ts[hi]) return [hi - 1, 1];
    while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (ts[mid] <= t) lo = mid; else hi = mid; }
    return [lo, (t - ts[lo]) / (ts[lo + 1] - ts[lo])];
  }
  const qa = new THREE.Quaternion(), qb = new THREE.Quaternion();
  function poseArm(t) {
    const [i, u] = bracket(times, t), j = Math.min(i + 1, times.length - 1);
    for (let f = 0; f < nFrames; f++) {
      const a = (i * nFrames + f) * 7, b = (j * nFrames + f) * 7, g = frameGroups[f];
      g.position.set(poses[a] + u * (poses[b] - poses[a]), poses[a + 1] + u * (poses[b + 1] - poses[a + 1]),
                     poses[a + 2] + u * (poses[b + 2] - poses[a + 2]));
      qa.set(poses[a + 3], poses[a + 4], poses[a + 5], poses[a + 6]);
      qb.set(poses[b + 3], poses[b + 4], poses[b + 5], poses[b + 6]);
      g.quaternion.copy(qa).slerp(qb, u);
    }
    if (marker.visible) {
      const [k, v] = bracket(targetTimes, t), m = Math.min(k + 1, targetTimes.length - 1);
      marker.position.set(targets[3 * k] + v * (targets[3 * m] - targets[3 * k]),
                          targets[3 * k + 1] + v * (targets[3 * m + 1] - targets[3 * k + 1]),
                          targets[3 * k + 2] + v * (targets[3 * m + 2] - targets[3 * k + 2]));
    }
  }

  // ---------------------------------------------------------------- controls and timeline
  const playButton = document.getElementById("play"), scrub = document.getElementById("scrub");
  const clock = document.getElementById("clock"), speedSelect = document.getElementById("speed");
  const timeline = document.getElementById("timeline"), nowLine = document.getElementById("now");
  scrub.max = String(duration);
  const rows = ROWS.filter(([row]) => D.marks.some((m) => m.row === row));
  const rowHeight = 5;
  timeline.height = Math.max(1, rows.length) * rowHeight + 2;
  function timelineSpan() {  // the x range (css px, in the canvas) that shows 0..duration: under the slider
    const c = timeline.getBoundingClientRect(), s = scrub.getBoundingClientRect();
    return [s.left - c.left + 7, s.width - 14];  // the range input's thumb travel
  }
  function drawTimeline() {
    const w = timeline.clientWidth, ctx = timeline.getContext("2d");
    timeline.width = w;
    const [x0, span] = timelineSpan();
    ctx.clearRect(0, 0, w, timeline.height);
    ctx.fillStyle = "#e4e6ea";
    ctx.fillRect(x0, 0, span, timeline.height);
    rows.forEach(([row, color], r) => {
      ctx.fillStyle = color;
      for (const m of D.marks) {
        if (m.row !== row) continue;
        const a = x0 + span * (m.t0 - D.dt) / duration, b = x0 + span * m.t1 / duration;
        ctx.fillRect(a, 1 + r * rowHeight, Math.max(1, b - a), rowHeight - 1);
      }
    });
    ctx.fillStyle = "#111";
    ctx.fillRect(x0 + span * time / duration - 1, 0, 2, timeline.height);
  }
  function describeNow() {
    const active = D.marks.filter((m) => m.t0 - D.dt < time && time <= m.t1 + 0.5 / 60);
    const text = active.map((m) => (m.peak === null ? m.label : `${m.row} ${m.label} ${(100 * m.peak).toFixed(0)} %`));
    // the arm glows while a condition is near (orange) or over (red) its limit
    const glow = active.some((m) => m.row === "violated") ? 0x6a0c00 : active.some((m) => m.row === "near") ? 0x4a2400 : 0;
    for (const m of armMaterials) m.emissive.setHex(glow);
    const legend = rows.map(([, color, label]) => `<span style="color:${color}">&#9632;</span> ${label}`).join("  ");
    nowLine.innerHTML = [legend, text.length ? "now: " + text.join(", ") : ""].filter(Boolean).join(" &nbsp;|&nbsp; ");
  }
  timeline.addEventListener("pointerdown", (e) => {
    const [x0, span] = timelineSpan();
    setTime(((e.clientX - timeline.getBoundingClientRect().left - x0) / span) * duration);
  });
  document.getElementById("legend").innerHTML =
    `<div class="title">${D.title}</div><div>${D.robot}, ${D.ee_frame}; validator: ${D.verdict}</div>` +
    `<div><span class="sw" style="background:#9aa3ad"></span>arm (${D.capsule_source}; glows near a limit)</div>` +
    `<div><span class="sw" style="background:#1f77b4"></span>executed ${D.ee_frame} path</div>` +
    (targets ? `<div><span class="sw" style="background:#8c8c8c"></span>target path` +
               (targetTimes ? ` (<span style="color:#2ca02c">&#9679;</span> now)` : "") + `</div>` : "") +
    (D.obstacles.length ? `<div><span class="sw" style="background:#c8773a"></span>obstacles</div>` : "");

  let time = Math.max(0, Math.min(duration, opts.t === undefined ? 0 : opts.t));
  let playing = opts.t === undefined || opts.play;
  let speed = opts.speed || 1;
  let dirty = true, last = null, rendered = 0;
  if ([...speedSelect.options].some((o) => parseFloat(o.value) === speed)) speedSelect.value = String(speed);
  speedSelect.addEventListener("change", () => { speed = parseFloat(speedSelect.value); });
  function setTime(t) { time = Math.max(0, Math.min(duration, t)); dirty = true; }
  function setPlaying(p) { playing = p; playButton.innerHTML = p ? "&#10074;&#10074;" : "&#9654;"; last = null; dirty = true; }
  playButton.addEventListener("click", () => setPlaying(!playing));
  scrub.addEventListener("input", () => { setTime(parseFloat(scrub.value)); });
  window.addEventListener("keydown", (e) => {
    if (e.code === "Space") { e.preventDefault(); setPlaying(!playing); }
    else if (e.code === "ArrowRight") setTime(time + 1 / 60);
    else if (e.code === "ArrowLeft") setTime(time - 1 / 60);
  });
  window.addEventListener("hashchange", () => {
    const o = parseHash();
    if (o.t !== undefined) { setTime(o.t); setPlaying(o.play); }
    if (o.speed) speed = o.speed;
    arm.visible = o.arm; dirty = true;
  });
  function resize() {
    renderer.setSize(host.clientWidth, host.clientHeight);
    camera.aspect = host.clientWidth / Math.max(1, host.clientHeight);
    camera.updateProjectionMatrix();
    dirty = true;
  }
  window.addEventListener("resize", resize);

  // ---------------------------------------------------------------- the loop; window.qpikView for tests and scripts
  const api = window.qpikView = {
    ready: false, startedAt: null, renderedTime: null,
    get time() { return time; }, get playing() { return playing; }, get frames() { return rendered; },
    get armShown() { return arm.visible; }, get pending() { return dirty; },
    duration, setTime, play: () => setPlaying(true), pause: () => setPlaying(false),
    // screen position (css px) of a posed frame's origin at the rendered time, for tests
    project(name) {
      const g = name === "base" ? base : frameGroups[D.frames.indexOf(name)];
      const v = g.getWorldPosition(new THREE.Vector3()).project(camera), r = renderer.domElement.getBoundingClientRect();
      return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
    },
  };
  function frame(now) {
    if (playing) {
      if (last !== null) time += ((now - last) / 1000) * speed;
      if (time > duration) time = 0;
      last = now;
      dirty = true;
    }
    if (dirty) {
      poseArm(time);
      describeNow();
      renderer.render(scene, camera);
      rendered++;
      scrub.value = String(time);
      clock.textContent = `${time.toFixed(3)} / ${duration.toFixed(3)} s`;
      drawTimeline();
      api.renderedTime = time;
      if (playing && api.startedAt === null) api.startedAt = performance.now();
      api.ready = true;
      dirty = false;
    }
    requestAnimationFrame(frame);
  }
  resize();
  placeCamera();
  setPlaying(playing);
  requestAnimationFrame(frame);
})();
