// lungplan serve's page: CT slices with the masks, the 3D scene, and plans to the target clicked,
// streamed from the server as the search improves them. It uses only the API (docs/serve.md).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const COLOURS = { bronchoscope: "#3cc47c", tube: "#ffd23f", needle: "#ff4fa3", target: "#ff3030" };
const NAMES = ["axial", "coronal", "sagittal"];
const $ = (id) => document.getElementById(id);

// What a test (or a curious user) can read: tests/serve/page.py waits on `done` and `plans`.
const station = (window.station = { ready: false, plans: 0, done: 0, plan: null, target: null, errors: [] });

// The address the page was opened with carries the token (?token=...); the server has set it as a
// cookie, which every request below sends. The address bar loses it, so that it is not kept in
// the history or shown on the screen.
if (new URLSearchParams(location.search).has("token")) history.replaceState(null, "", location.pathname);

const ws = await (await fetch("/api/workspace")).json();
const A = ws.grid.index_to_lps;
const M = [
  [A[0], A[1], A[2]],
  [A[4], A[5], A[6]],
  [A[8], A[9], A[10]],
];
function invert3(m) {
  const [a, b, c] = m[0], [d, e, f] = m[1], [g, h, i] = m[2];
  const det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g);
  return [
    [(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
    [(f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det],
    [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det],
  ];
}
const Minv = invert3(M);
const toLps = (q) => [0, 1, 2].map((r) => M[r][0] * q[0] + M[r][1] * q[1] + M[r][2] * q[2] + A[4 * r + 3]);
const toIjk = (p) => {
  const d = [p[0] - A[3], p[1] - A[7], p[2] - A[11]];
  return [0, 1, 2].map((r) => Minv[r][0] * d[0] + Minv[r][1] * d[1] + Minv[r][2] * d[2]);
};
const position = (m) => [m[3], m[7], m[11]]; // a pose's 4x4, row-major

// ---- slices ----------------------------------------------------------------------------------
const views = {};
for (const name of NAMES) {
  const v = ws.views[name];
  const canvas = $(name);
  const pw = v.width * v.h_spacing, ph = v.height * v.v_spacing;
  const s = Math.min(canvas.width / pw, canvas.height / ph);
  const view = {
    ...v, name, canvas, scale: s,
    ox: (canvas.width - pw * s) / 2, oy: (canvas.height - ph * s) / 2,
    index: Math.floor(v.count / 2), image: document.createElement("canvas"), slice: null,
  };
  view.image.width = v.width;
  view.image.height = v.height;
  views[name] = view;
  const range = $(name + "-index");
  range.max = v.count - 1;
  range.value = view.index;
  range.addEventListener("input", () => { view.index = Number(range.value); loadSlice(view); });
}
// A point's place in a view: canvas x, y and its distance from the slice (voxels).
function project(view, p) {
  const q = toIjk(p);
  const col = view.h_flip ? view.width - 1 - q[view.h_axis] : q[view.h_axis];
  const row = view.v_flip ? view.height - 1 - q[view.v_axis] : q[view.v_axis];
  return {
    x: view.ox + (col + 0.5) * view.h_spacing * view.scale,
    y: view.oy + (row + 0.5) * view.v_spacing * view.scale,
    off: q[view.slice_axis] - view.index,
  };
}
// A canvas point's voxel in a view (null outside the image).
function unproject(view, x, y) {
  const col = Math.floor((x - view.ox) / (view.h_spacing * view.scale));
  const row = Math.floor((y - view.oy) / (view.v_spacing * view.scale));
  if (col < 0 || row < 0 || col >= view.width || row >= view.height) return null;
  const ijk = [0, 0, 0];
  ijk[view.h_axis] = view.h_flip ? view.width - 1 - col : col;
  ijk[view.v_axis] = view.v_flip ? view.height - 1 - row : row;
  ijk[view.slice_axis] = view.index;
  return ijk;
}

const layers = () => [...document.querySelectorAll("#layers input")].reduce((m, i) => m | (i.checked ? Number(i.dataset.flag) : 0), 0);
const TINTS = [[1, [90, 140, 255], 0.12], [2, [80, 220, 255], 0.5], [4, [255, 60, 60], 0.5], [16, [255, 150, 30], 0.65]];

async function loadSlice(view) {
  const url = `/api/slice/${view.name}/${view.index}?level=${$("level").value}&window=${$("window").value}`;
  const res = await fetch(url);
  if (!res.ok) { station.errors.push(await res.text()); return; }
  view.slice = new Uint8Array(await res.arrayBuffer());
  $(view.name + "-at").textContent = view.index;
  paintSlice(view);
}
function paintSlice(view) {
  if (!view.slice) return;
  const n = view.width * view.height, on = layers();
  const ctx = view.image.getContext("2d");
  const img = ctx.createImageData(view.width, view.height);
  for (let k = 0; k < n; ++k) {
    let r = view.slice[k], g = r, b = r;
    const flags = view.slice[n + k] & on;
    for (const [flag, c, alpha] of TINTS)
      if (flags & flag) r += (c[0] - r) * alpha, g += (c[1] - g) * alpha, b += (c[2] - b) * alpha;
    img.data[4 * k] = r, img.data[4 * k + 1] = g, img.data[4 * k + 2] = b, img.data[4 * k + 3] = 255;
  }
  ctx.putImageData(img, 0, 0);
  drawView(view);
}
function drawView(view) {
  const ctx = view.canvas.getContext("2d");
  ctx.fillStyle = "#000";
  ctx.fillRect(0, 0, view.canvas.width, view.canvas.height);
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(view.image, view.ox, view.oy, view.width * view.h_spacing * view.scale, view.height * view.v_spacing * view.scale);
  const plan = station.plan;
  if (plan && plan.status === "found")
    for (const stage of ["bronchoscope", "tube", "needle"]) {
      const poses = plan.stages[stage] || [];
      if (poses.length < 2) continue;
      ctx.strokeStyle = COLOURS[stage];
      ctx.lineWidth = stage === "bronchoscope" ? 3 : 2.5;
      ctx.beginPath();
      poses.forEach((m, i) => {
        const q = project(view, position(m));
        if (i === 0) ctx.moveTo(q.x, q.y);
        else ctx.lineTo(q.x, q.y);
      });
      ctx.stroke();
    }
  if (station.target) {
    const q = project(view, station.target);
    ctx.strokeStyle = COLOURS.target;
    ctx.globalAlpha = Math.abs(q.off) < 1 ? 1 : 0.45;
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.arc(q.x, q.y, 6, 0, 2 * Math.PI);
    ctx.moveTo(q.x - 11, q.y), ctx.lineTo(q.x - 3, q.y), ctx.moveTo(q.x + 3, q.y), ctx.lineTo(q.x + 11, q.y);
    ctx.moveTo(q.x, q.y - 11), ctx.lineTo(q.x, q.y - 3), ctx.moveTo(q.x, q.y + 3), ctx.lineTo(q.x, q.y + 11);
    ctx.stroke();
    ctx.globalAlpha = 1;
  }
}
const drawAll = () => NAMES.forEach((n) => drawView(views[n]));

// The other views move to the target's slices, so that it shows in all three.
function centreOn(p, except) {
  const q = toIjk(p).map(Math.round);
  const loads = [];
  for (const name of NAMES) {
    const v = views[name];
    if (name === except) continue;
    const index = Math.min(v.count - 1, Math.max(0, q[v.slice_axis]));
    if (index !== v.index) {
      v.index = index;
      $(name + "-index").value = index;
      loads.push(loadSlice(v));
    }
  }
  return Promise.all(loads);
}

// Click to set the target, drag to move it; it is planned for when the button comes up.
for (const name of NAMES) {
  const view = views[name];
  let dragging = false;
  const at = (e) => {
    const r = view.canvas.getBoundingClientRect();
    const ijk = unproject(view, e.clientX - r.left, e.clientY - r.top);
    return ijk ? toLps(ijk) : null;
  };
  view.canvas.addEventListener("mousedown", (e) => {
    const p = at(e);
    if (!p) return;
    dragging = true;
    station.target = p;
    drawAll();
  });
  view.canvas.addEventListener("mousemove", (e) => {
    if (!dragging) return;
    const p = at(e);
    if (p) { station.target = p; drawAll(); }
  });
  const release = (e) => {
    if (!dragging) return;
    dragging = false;
    const p = at(e) || station.target;
    station.target = p;
    centreOn(p, name);
    plan(p);
  };
  view.canvas.addEventListener("mouseup", release);
  view.canvas.addEventListener("mouseleave", release);
}

// ---- planning --------------------------------------------------------------------------------
let source = null;
const made = [];
// The 3D view turns to a new target: from the front and a little above, 270 mm away.
function lookAt3d(p) {
  controls.target.set(...p);
  camera.position.set(p[0] + 60, p[1] - 250, p[2] + 80);
  controls.update();
}
function plan(p) {
  if (source) source.close();
  lookAt3d(p);
  station.plan = null;
  setStatus("planning", `planning to (${p.map((x) => x.toFixed(1)).join(", ")}) LPS ...`);
  $("numbers").innerHTML = "";
  drawAll();
  drawPlan3d(null);
  // The robot chosen (the config's robots, when it has more than its own): each plan is made for one.
  const robot = $("robot").value || "default";
  const asked = robot === "default" ? "" : `&robot=${encodeURIComponent(robot)}`;
  source = new EventSource(`/api/plan/stream?target=${p.join(",")}&frame=LPS${asked}`);
  const mine = source;
  source.addEventListener("plan", (e) => {
    if (mine !== source) return;
    station.plan = JSON.parse(e.data);
    station.plans += 1;
    setStatus("planning", `found, improving: cost ${station.plan.cost.toFixed(3)} ...`);
    drawAll();
    drawPlan3d(station.plan);
  });
  source.addEventListener("done", (e) => {
    if (mine !== source) return;
    source.close();
    source = null;
    const final = JSON.parse(e.data);
    station.plan = final;
    station.done += 1;
    made.push(final.id);
    $("save").disabled = false;
    setStatus(final.status === "found" ? "found" : "missed",
      final.status === "found" ? `plan ${final.id}: found and verified` : `plan ${final.id}: ${final.status}`);
    showNumbers(final, robot);
    drawAll();
    drawPlan3d(final);
  });
  source.addEventListener("failure", (e) => {
    if (mine !== source) return;
    source.close();
    source = null;
    const why = JSON.parse(e.data).error;
    station.errors.push(why);
    setStatus("missed", why);
  });
}
function setStatus(state, text) {
  $("status").dataset.state = state;
  $("status").textContent = text;
}
const mm = (x) => `${Number(x).toFixed(1)} mm`;
const pathLength = (poses) => poses.reduce((s, m, i) => (i ? s + Math.hypot(...position(m).map((x, k) => x - position(poses[i - 1])[k])) : 0), 0);
// The numbers the page shows, each row named (data-key) for tests/serve/page.py.
function showNumbers(plan, robot) {
  const rows = [];
  const add = (key, label, value, flag) => rows.push(`<tr data-key="${key}"><td>${label}</td><td${flag ? ' class="flag"' : ""}>${value}</td></tr>`);
  const d = plan.details || {};
  if (ws.robots.length > 1) add("robot", "robot", robot);
  if (plan.status === "found") {
    const m = d.margin || {};
    const least = Math.min(...["base_mm", "tip_along_mm", "tip_across_mm", "depth_mm"].filter((k) => k in m).map((k) => m[k]));
    if (Number.isFinite(least))
      add("margin", "margin", `${least.toFixed(1)} mm, ${Number(m.direction_deg ?? 0).toFixed(0)} deg${(m.witnesses || []).length ? "" : " (unverified)"}`,
        least < 2 || (m.direction_deg ?? 0) < 3);
    add("bronchoscope_mm", "bronchoscope", mm(pathLength(plan.stages.bronchoscope || [])));
    add("tube_mm", "tube", mm(plan.lengths_mm.tube));
    add("needle_mm", "needle", mm(plan.lengths_mm.needle));
    const v = d.verification || {};
    if ("piercing_angle_deg" in v) add("piercing_angle_deg", "piercing angle", `${v.piercing_angle_deg.toFixed(1)} deg`);
    if ("needle_clearance_mm" in v) add("needle_clearance_mm", "needle clearance", mm(v.needle_clearance_mm));
    add("cost", "cost", plan.cost.toFixed(3));
    if ("risk_cost" in d) add("risk_cost", "risk", d.risk_cost.toFixed(3));
    add("time_to_first_plan_s", "first plan", `${(plan.time_to_first_plan_s * 1000).toFixed(0)} ms`);
  } else {
    add("reason", "why not", d.reason || plan.status);
    const c = d.certificate;
    if (c && c.shortest_needle_mm) add("needed_mm", "a needle would need", `at least ${mm(c.shortest_needle_mm)}`);
  }
  add("planning_time_s", "planning time", `${Number(plan.planning_time_s).toFixed(2)} s`);
  $("numbers").innerHTML = rows.join("");
}
$("save").addEventListener("click", async () => {
  const res = await fetch("/api/save", {
    method: "POST",
    headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ ids: made }),
  });
  const j = await res.json();
  $("saved").textContent = res.ok ? `saved ${j.saved} plan(s)` : j.error;
});
for (const id of ["level", "window"]) $(id).addEventListener("change", () => NAMES.forEach((n) => loadSlice(views[n])));
for (const box of document.querySelectorAll("#layers input")) box.addEventListener("change", () => NAMES.forEach((n) => paintSlice(views[n])));

// ---- 3D --------------------------------------------------------------------------------------
const holder = $("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
holder.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1a1a1e);
scene.add(new THREE.AmbientLight(0xffffff, 0.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(40, 1, 0.5, 5000);
camera.up.set(0, 0, 1);
const controls = new OrbitControls(camera, renderer.domElement);
const centre = toLps([ws.grid.size[0] / 2, ws.grid.size[1] / 2, ws.grid.size[2] / 2]);
const extent = Math.max(...ws.grid.size.map((n, k) => n * ws.grid.spacing[k]));
controls.target.set(...centre);
camera.position.set(centre[0], centre[1] - 1.6 * extent, centre[2] + 0.3 * extent); // seen from the front
controls.update();
const render = () => {
  sun.position.copy(camera.position);
  renderer.render(scene, camera);
};
controls.addEventListener("change", render);
function resize() {
  const w = holder.clientWidth, h = holder.clientHeight;
  renderer.setSize(w, h);
  camera.aspect = w / Math.max(1, h);
  camera.updateProjectionMatrix();
  render();
}
window.addEventListener("resize", resize);
resize();

async function addMesh(name, colour, opacity) {
  const res = await fetch(`/api/mesh/${name}`);
  if (!res.ok) return;
  const buf = await res.arrayBuffer();
  const [nv, nt] = new Uint32Array(buf, 0, 2);
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(buf, 8, 3 * nv), 3));
  g.setIndex(new THREE.BufferAttribute(new Uint32Array(buf, 8 + 12 * nv, 3 * nt), 1));
  g.computeVertexNormals();
  const mat = new THREE.MeshLambertMaterial({ color: colour, transparent: opacity < 1, opacity, depthWrite: opacity >= 1, side: opacity < 1 ? THREE.DoubleSide : THREE.FrontSide });
  const mesh = new THREE.Mesh(g, mat);
  mesh.renderOrder = opacity < 1 ? 1 : 0;
  scene.add(mesh);
  render();
}

const planGroup = new THREE.Group();
scene.add(planGroup);
function drawPlan3d(plan) {
  for (const c of [...planGroup.children]) {
    planGroup.remove(c);
    c.geometry.dispose();
  }
  if (station.target) {
    const dot = new THREE.Mesh(new THREE.SphereGeometry(2.5, 16, 12), new THREE.MeshBasicMaterial({ color: COLOURS.target, depthTest: false }));
    dot.position.set(...station.target);
    planGroup.add(dot);
  }
  if (plan && plan.status === "found") {
    const r = plan.robot || ws.robot; // the robot the plan was made for
    const radius = { bronchoscope: r.bronchoscope_diameter_mm / 2, tube: Math.max(0.8, r.tube_diameter_mm / 2), needle: Math.max(0.8, r.needle_diameter_mm / 2) };
    for (const stage of ["bronchoscope", "tube", "needle"]) {
      const pts = (plan.stages[stage] || []).map((m) => new THREE.Vector3(...position(m)));
      if (pts.length < 2) continue;
      const curve = new THREE.CatmullRomCurve3(pts);
      const g = new THREE.TubeGeometry(curve, Math.min(400, 4 * pts.length), radius[stage], 10, false);
      planGroup.add(new THREE.Mesh(g, new THREE.MeshBasicMaterial({ color: COLOURS[stage], depthTest: false })));
    }
    planGroup.children.forEach((c) => (c.renderOrder = 2));
  }
  render();
}

// For tests/serve/page.py: where a point shows in a view (page pixels), an element's box, the numbers.
station.pixelOf = (name, p) => {
  const v = views[name], q = project(v, p), r = v.canvas.getBoundingClientRect();
  return [r.left + q.x, r.top + q.y];
};
station.box = (id) => {
  const r = $(id).getBoundingClientRect();
  return [r.left, r.top, r.width, r.height];
};
station.numbers = () => Object.fromEntries([...document.querySelectorAll("#numbers tr")].map((tr) => [tr.dataset.key, tr.children[1].textContent]));
station.index = (name) => views[name].index;
station.show = (p) => centreOn(p, null);

// ---- start -----------------------------------------------------------------------------------
// The robots to plan for: the config's own ("default") and its variants; a change replans the target.
for (const r of ws.robots) {
  const o = document.createElement("option");
  o.value = r.name;
  o.textContent = r.name === "default" ? "default (the config's robot)" : `${r.name} (bronchoscope ${r.robot.bronchoscope_diameter_mm} mm, needle ${r.robot.needle_max_length_mm} mm)`;
  $("robot").appendChild(o);
}
$("robot-row").hidden = ws.robots.length < 2;
$("robot").addEventListener("change", () => {
  if (station.target) plan(station.target);
});
const list = $("nodules");
for (const n of ws.nodules) {
  const li = document.createElement("li");
  li.innerHTML = `<a data-id="${n.id}">${n.id}</a> <span class="note">(${n.lps.map((x) => x.toFixed(0)).join(", ")})</span>`;
  li.querySelector("a").addEventListener("click", () => {
    station.target = n.lps;
    centreOn(n.lps, null);
    drawAll();
    plan(n.lps);
  });
  list.appendChild(li);
}
if (ws.nodules.length) centreOn(ws.nodules[0].lps, null);
await Promise.all(NAMES.map((n) => loadSlice(views[n])));
station.ready = true;
Promise.all([addMesh("lungs", 0x8fa8c8, 0.12), addMesh("airways", 0xd8d0c0, 1), addMesh("vessels", 0xc04040, 0.55), addMesh("nodules", 0xff9a30, 1)]).then(() => (station.meshes = true));
