// lungplan review page: the plan in 3D over the anatomy, with CT slices through the target.
// Data comes from the page's <script type="application/json" id="lungplan-data">; three.js and
// its OrbitControls come through the page's import map (vendored, no network).
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const data = JSON.parse(document.getElementById("lungplan-data").textContent);
let started = false; // draw() waits until everything is built

function bytes(b64) {
  const s = atob(b64);
  const out = new Uint8Array(s.length);
  for (let i = 0; i < s.length; ++i) out[i] = s.charCodeAt(i);
  return out;
}
const floats = (b64) => new Float32Array(bytes(b64).buffer);
const uints = (b64) => new Uint32Array(bytes(b64).buffer);
// Colours are sRGB as the legend gives them (not three.js's linear working space).
const srgb = (c) => new THREE.Color().setRGB(c[0], c[1], c[2], THREE.SRGBColorSpace);
const css = (c) => `rgb(${Math.round(c[0] * 255)}, ${Math.round(c[1] * 255)}, ${Math.round(c[2] * 255)})`;

// Two scenes: the anatomy and the slices (depth-tested together), then the plan over them, so
// that no organ hides it.
const anatomy = new THREE.Scene();
const plan = new THREE.Scene();
anatomy.background = new THREE.Color(0x1a1a1e);
anatomy.add(new THREE.AmbientLight(0xffffff, 0.55));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
anatomy.add(sun);

const view = document.getElementById("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
renderer.autoClear = false;
view.appendChild(renderer.domElement);
const camera = new THREE.PerspectiveCamera(40, 1, 0.5, 5000);
camera.up.set(0, 0, 1); // superior is up (LPS millimetres throughout)
const controls = new OrbitControls(camera, renderer.domElement);

const objects = new Map();
for (const o of data.objects) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(floats(o.positions), 3));
  g.setIndex(new THREE.BufferAttribute(uints(o.indices), 1));
  let material;
  if (o.kind === "plan") {
    // Unlit, in the legend's colours.
    material = new THREE.MeshBasicMaterial({ color: srgb(o.colour) });
  } else {
    g.computeVertexNormals();
    material = new THREE.MeshLambertMaterial({
      color: srgb(o.colour),
      transparent: o.opacity < 1,
      opacity: o.opacity,
      depthWrite: o.opacity >= 1,
      side: o.opacity < 1 ? THREE.DoubleSide : THREE.FrontSide,
    });
  }
  if (o.colours) {
    // Vertex colours are sRGB too; three.js wants them linear.
    const lin = floats(o.colours).map((c) => (c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4)));
    g.setAttribute("color", new THREE.BufferAttribute(lin, 3));
    material.vertexColors = true;
    material.color.set(0xffffff);
  }
  const mesh = new THREE.Mesh(g, material);
  mesh.name = o.name;
  mesh.renderOrder = o.opacity < 1 ? 1 : 0;
  (o.kind === "plan" ? plan : anatomy).add(mesh);
  objects.set(o.name, mesh);
}

// CT slices through the target: three planes of a crop around it, each moved with its slider.
const slices = data.slices;
const planes = {};
if (slices) {
  const voxels = bytes(slices.data);
  const [nx, ny, nz] = slices.size;
  const at = (i, j, k) => voxels[i + nx * (j + ny * k)];
  const make = (axis) => {
    const [w, h] = axis === 2 ? [nx, ny] : axis === 1 ? [nx, nz] : [ny, nz];
    const tex = new THREE.DataTexture(new Uint8Array(w * h * 4), w, h, THREE.RGBAFormat);
    tex.colorSpace = THREE.SRGBColorSpace;
    tex.magFilter = THREE.LinearFilter;
    const g = new THREE.BufferGeometry();
    const m = new THREE.MeshBasicMaterial({ map: tex, side: THREE.DoubleSide, transparent: true, opacity: 0.85 });
    const mesh = new THREE.Mesh(g, m);
    anatomy.add(mesh);
    const set = (index) => {
      const px = tex.image.data;
      for (let b = 0; b < h; ++b)
        for (let a = 0; a < w; ++a) {
          const v = axis === 2 ? at(a, b, index) : axis === 1 ? at(a, index, b) : at(index, a, b);
          const o = 4 * (a + w * b);
          px[o] = px[o + 1] = px[o + 2] = v;
          px[o + 3] = 255;
        }
      tex.needsUpdate = true;
      // The quad's corners: voxel edges of the crop, in LPS mm.
      const s = slices.spacing, o0 = slices.origin;
      const lo = [o0[0] - s[0] / 2, o0[1] - s[1] / 2, o0[2] - s[2] / 2];
      const hi = [lo[0] + nx * s[0], lo[1] + ny * s[1], lo[2] + nz * s[2]];
      const c = o0[axis] + index * s[axis];
      const corner = (u, v) => {
        const p = [0, 0, 0];
        const [ua, va] = axis === 2 ? [0, 1] : axis === 1 ? [0, 2] : [1, 2];
        p[axis] = c;
        p[ua] = u ? hi[ua] : lo[ua];
        p[va] = v ? hi[va] : lo[va];
        return p;
      };
      const q = [corner(0, 0), corner(1, 0), corner(1, 1), corner(0, 1)];
      g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(q.flat()), 3));
      g.setAttribute("uv", new THREE.BufferAttribute(new Float32Array([0, 0, 1, 0, 1, 1, 0, 1]), 2));
      g.setIndex([0, 1, 2, 0, 2, 3]);
      g.computeBoundingSphere();
      return c;
    };
    return { mesh, set, count: [nx, ny, nz][axis] };
  };
  const names = { 2: "axial", 1: "coronal", 0: "sagittal" };
  const box = document.getElementById("slices");
  for (const axis of [2, 1, 0]) {
    const p = make(axis);
    planes[names[axis]] = p;
    const row = document.createElement("div");
    row.className = "slider";
    const label = document.createElement("label");
    const input = document.createElement("input");
    input.type = "range";
    input.min = 0;
    input.max = p.count - 1;
    input.value = slices.target_index[axis];
    const show = document.createElement("input");
    show.type = "checkbox";
    show.checked = axis !== 0;
    p.mesh.visible = show.checked;
    show.onchange = () => { p.mesh.visible = show.checked; draw(); };
    const update = () => {
      const mm = p.set(Number(input.value));
      label.textContent = `${names[axis]} ${"xyz"[axis]} = ${mm.toFixed(1)} mm`;
      draw();
    };
    input.oninput = update;
    row.append(show, label, input);
    box.appendChild(row);
    update();
  }
  document.getElementById("slices-source").textContent = slices.source;
}

// Toggles: one per object, grouped.
const toggles = document.getElementById("objects");
for (const o of data.objects) {
  const row = document.createElement("label");
  const box = document.createElement("input");
  box.type = "checkbox";
  box.checked = true;
  box.dataset.object = o.name;
  box.onchange = () => { objects.get(o.name).visible = box.checked; draw(); };
  const swatch = document.createElement("span");
  swatch.className = "swatch";
  swatch.style.background = css(o.colour);
  row.append(box, swatch, document.createTextNode(" " + o.label));
  toggles.appendChild(row);
}

// Legend and numbers.
const legend = document.getElementById("legend");
for (const [name, c] of data.legend) {
  const row = document.createElement("div");
  const sw = document.createElement("span");
  sw.className = "swatch";
  sw.style.background = Array.isArray(c[0]) ? `linear-gradient(90deg, ${css(c[0])}, ${css(c[1])})` : css(c);
  row.append(sw, document.createTextNode(" " + name));
  legend.appendChild(row);
}
const table = document.getElementById("numbers");
for (const [k, v] of data.numbers) {
  const tr = table.insertRow();
  tr.insertCell().textContent = k;
  tr.insertCell().textContent = v;
}
document.getElementById("title").textContent = data.title;

// Orientation marker: the patient's axes, lettered, in a corner, turning with the camera.
const marker = new THREE.Scene();
const markerCamera = new THREE.OrthographicCamera(-1.6, 1.6, 1.6, -1.6, 0.1, 10);
markerCamera.up.set(0, 0, 1);
function letter(text, colour) {
  const c = document.createElement("canvas");
  c.width = c.height = 64;
  const g = c.getContext("2d");
  g.fillStyle = colour;
  g.font = "bold 44px sans-serif";
  g.textAlign = "center";
  g.textBaseline = "middle";
  g.fillText(text, 32, 34);
  const s = new THREE.Sprite(new THREE.SpriteMaterial({ map: new THREE.CanvasTexture(c) }));
  s.scale.set(0.55, 0.55, 1);
  return s;
}
for (const [dir, plus, minus, colour] of [
  [new THREE.Vector3(1, 0, 0), "L", "R", "#ff6b6b"],
  [new THREE.Vector3(0, 1, 0), "P", "A", "#7bd88f"],
  [new THREE.Vector3(0, 0, 1), "S", "I", "#6fa8ff"],
]) {
  marker.add(new THREE.ArrowHelper(dir, new THREE.Vector3(), 0.9, colour, 0.25, 0.15));
  const p = letter(plus, colour), m = letter(minus, colour);
  p.position.copy(dir).multiplyScalar(1.25);
  m.position.copy(dir).multiplyScalar(-1.0);
  marker.add(p, m);
}

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}

function draw() {
  if (!started) return;
  sun.position.copy(camera.position);
  renderer.setViewport(0, 0, view.clientWidth, view.clientHeight);
  renderer.clear();
  renderer.render(anatomy, camera);
  renderer.clearDepth();
  renderer.render(plan, camera);
  // The marker: same orientation as the camera, fixed size, bottom left.
  const d = new THREE.Vector3().subVectors(camera.position, controls.target).normalize().multiplyScalar(4);
  markerCamera.position.copy(d);
  markerCamera.up.copy(camera.up);
  markerCamera.lookAt(0, 0, 0);
  renderer.clearDepth();
  renderer.setViewport(8, 8, 130, 130);
  renderer.render(marker, markerCamera);
}

const cam = data.camera;
controls.target.set(...cam.target);
camera.position.set(
  cam.target[0] - cam.direction[0] * cam.distance,
  cam.target[1] - cam.direction[1] * cam.distance,
  cam.target[2] - cam.direction[2] * cam.distance,
);
controls.addEventListener("change", draw);
window.addEventListener("resize", () => { resize(); draw(); });
resize();
controls.update();
started = true;
draw();
window.lungplanReady = true;
