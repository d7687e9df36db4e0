#!/usr/bin/python3
"""Review outputs read back by independent readers, on a workspace that lungplan-export wrote:

    /usr/bin/python3 tests/review/check.py WORKSPACE [--node-modules third_party/npm/node_modules]
                                           [--chromium chromium] [--parts meshes,gltf,images,pages,slicer]

- meshes: every PLY, OBJ, STL and GLB in meshes/ through VTK's readers (python3-vtk9, the readers
  3D Slicer loads models with). The PLY's points, triangles and byte colours equal what a plain
  parse of its header and data gives; the OBJ and the STL hold the same points and triangles; the
  OBJ's materials (.mtl) give each object the colour its PLY vertices have; the GLB holds each
  object as its own named node with the same counts, at the same place once its root matrix is
  applied (VTK applies it: metres, +Y up), and its material colour.
- gltf: the Khronos glTF validator (npm gltf-validator) reports 0 errors for meshes/scene.glb, and
  the scene has one named node per object (anatomy and each plan's four).
- images: in each plan's review sheet (qc/review/<id>.png), each stage of the plan (bronchoscope,
  tube, needle, target) covers at least 200 pixels in each 3D panel, counted by its colour.
- pages: each plan's review page (qc/review/<id>.html) loads in headless Chromium with no console
  error, and its screenshot shows the bronchoscope, tube, needle and target colours.
- slicer: meshes/scene.mrml is well-formed XML, names only files that exist and every mesh file
  of the anatomy and the plans.
Exits 1 listing every failure.
"""

import argparse
import json
import os
import re
import struct
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(Path(__file__).resolve().parent))
failures = []


def check(ok, what):
    if not ok:
        failures.append(what)
    return ok


# The palette of export/scene.hpp (RGB in [0, 1]).
BRONCHOSCOPE = (0.15, 0.35, 1.0)
TUBE = (0.0, 0.9, 0.9)
TARGET = (0.95, 0.1, 0.95)


def needle_at_risk(w):
    return (0.65 * (1 - w), 1.0 - 0.6 * w, 0.65 * (1 - w))


# ---------------------------------------------------------------------------------------------
# Plain parsers (numpy), to compare VTK's reading with.


def parse_ply(path):
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode("ascii").splitlines()
    nv = int(next(l for l in header if l.startswith("element vertex")).split()[2])
    nf = int(next(l for l in header if l.startswith("element face")).split()[2])
    props = [l.split()[1:] for l in header if l.startswith("property") and "list" not in l]
    check(props == [["float", "x"], ["float", "y"], ["float", "z"], ["uchar", "red"], ["uchar", "green"],
                    ["uchar", "blue"], ["uchar", "alpha"]], f"{path.name}: vertex properties {props}")
    vt = np.dtype([("p", "<f4", 3), ("c", "u1", 4)])
    verts = np.frombuffer(data, vt, nv, end)
    ft = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    faces = np.frombuffer(data, ft, nf, end + nv * vt.itemsize)
    check(end + nv * vt.itemsize + nf * ft.itemsize == len(data), f"{path.name}: size does not match its header")
    check(bool(np.all(faces["n"] == 3)), f"{path.name}: a face that is not a triangle")
    return verts["p"].astype(float), faces["i"].astype(np.int64), verts["c"]


def parse_obj(path):
    objects, verts, tris = [], [], []
    for line in path.read_text().splitlines():
        if line.startswith("o "):
            objects.append([line[2:].strip(), len(verts)])
        elif line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            tris.append([int(x.split("/")[0]) - 1 for x in line.split()[1:4]])
    return objects, np.array(verts), np.array(tris, dtype=np.int64)


def parse_mtl(path):
    out, name = {}, None
    for line in path.read_text().splitlines():
        f = line.split()
        if not f:
            continue
        if f[0] == "newmtl":
            name = f[1]
            out[name] = {}
        elif f[0] in ("Kd", "d") and name:
            out[name][f[0]] = [float(x) for x in f[1:]]
    return out


def glb_json(path):
    data = path.read_bytes()
    (length,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + length])


# ---------------------------------------------------------------------------------------------
# VTK


def vtk_poly(reader_cls, path):
    import vtk  # noqa: PLC0415 (only this part needs it)
    from vtk.util.numpy_support import vtk_to_numpy  # noqa: PLC0415

    r = reader_cls()
    r.SetFileName(str(path))
    r.Update()
    o = r.GetOutput()
    pts = vtk_to_numpy(o.GetPoints().GetData()).astype(float) if o.GetNumberOfPoints() else np.zeros((0, 3))
    polys = vtk_to_numpy(o.GetPolys().GetData()).reshape(-1, 4) if o.GetNumberOfCells() else np.zeros((0, 4), int)
    arrays = {o.GetPointData().GetArrayName(i): vtk_to_numpy(o.GetPointData().GetArray(i))
              for i in range(o.GetPointData().GetNumberOfArrays())}
    return pts, polys, arrays


def check_meshes(meshes):
    import vtk  # noqa: PLC0415

    plys = sorted(meshes.glob("*.ply"))
    check(len(plys) > 0, f"no PLY files in {meshes}")
    objects_of = {}
    for ply in plys:
        stem = ply.stem
        p, f, c = parse_ply(ply)
        vp, vf, va = vtk_poly(vtk.vtkPLYReader, ply)
        check(vp.shape == p.shape and np.allclose(vp, p), f"{ply.name}: VTK reads other points")
        check(bool(np.all(vf[:, 0] == 3)) and np.array_equal(vf[:, 1:], f), f"{ply.name}: VTK reads other triangles")
        check("RGBA" in va and np.array_equal(va.get("RGBA"), c), f"{ply.name}: VTK reads other colours")
        obj = meshes / f"{stem}.obj"
        if check(obj.exists(), f"{obj.name} missing beside {ply.name}"):
            objects, ov, of = parse_obj(obj)
            vp, vf, _ = vtk_poly(vtk.vtkOBJReader, obj)
            check(vp.shape == p.shape and np.allclose(vp, p, atol=2e-3), f"{obj.name}: VTK reads other points than the PLY's")
            check(np.array_equal(vf[:, 1:], f), f"{obj.name}: VTK reads other triangles than the PLY's")
            check(np.allclose(ov, p, atol=2e-3) and np.array_equal(of, f), f"{obj.name}: not the PLY's mesh")
            mtl = parse_mtl(meshes / f"{stem}.mtl")
            bounds = [o[1] for o in objects] + [len(ov)]
            for (name, first), last in zip(objects, bounds[1:]):
                m = mtl.get(name)
                if not check(m is not None, f"{stem}.mtl has no material {name}"):
                    continue
                colours = c[first:last]
                if len(np.unique(colours, axis=0)) == 1:  # a uniform object: its material's colour
                    want = np.round(np.array(m["Kd"] + m["d"]) * 255)
                    check(np.abs(colours[0].astype(float) - want).max() <= 1,
                          f"{stem}: {name}'s PLY colour {colours[0]} is not its material's {want}")
            objects_of[stem] = (objects, len(ov), len(of), p)
        stl = meshes / f"{stem}.stl"
        if check(stl.exists(), f"{stl.name} missing beside {ply.name}"):
            vp, vf, _ = vtk_poly(vtk.vtkSTLReader, stl)
            check(len(vf) == len(f), f"{stl.name}: {len(vf)} triangles, the PLY has {len(f)}")
            check(np.allclose(vp.min(0), p.min(0), atol=1e-3) and np.allclose(vp.max(0), p.max(0), atol=1e-3),
                  f"{stl.name}: other bounds than the PLY's")
    return objects_of


def check_glb(meshes, objects_of):
    import vtk  # noqa: PLC0415
    from vtk.util.numpy_support import vtk_to_numpy  # noqa: PLC0415

    glb = meshes / "scene.glb"
    if not check(glb.exists(), f"{glb} missing"):
        return
    j = glb_json(glb)
    root = j["nodes"][j["scenes"][j["scene"]]["nodes"][0]]
    m = np.array(root["matrix"]).reshape(4, 4).T
    check(np.allclose(m[:3, :3] @ m[:3, :3].T, 1e-6 * np.eye(3)) and np.linalg.det(m[:3, :3]) > 0,
          "the GLB root matrix is not a rotation scaled to metres")
    check(np.allclose(m[:3, :3] @ [0, 0, 1], [0, 0.001, 0]), "the GLB root matrix does not put superior at +Y")
    nodes = [j["nodes"][k] for k in root["children"]]
    names = [n.get("name") for n in nodes]
    check(len(set(names)) == len(names) and all(names), f"GLB node names not unique: {names}")
    # Every object of the mesh files is a node of its own.
    by_name = {}
    for stem, (objects, nv, _, p) in objects_of.items():
        bounds = [o[1] for o in objects] + [nv]
        for (name, first), last in zip(objects, bounds[1:]):
            by_name[name] = p[first:last]
    missing = sorted(set(by_name) - set(names))
    check(not missing, f"objects without a GLB node: {missing}")
    r = vtk.vtkGLTFReader()
    r.SetFileName(str(glb))
    r.Update()
    it = r.GetOutput().NewIterator()
    it.InitTraversal()
    leaves = []
    while not it.IsDoneWithTraversal():
        leaves.append(it.GetCurrentDataObject())
        it.GoToNextItem()
    check(len(leaves) == len(nodes), f"VTK reads {len(leaves)} meshes from the GLB, it has {len(nodes)} nodes")
    for node, leaf in zip(nodes, leaves):
        mesh = j["meshes"][node["mesh"]]
        prim = mesh["primitives"][0]
        mat = j["materials"][prim["material"]]
        name = node["name"]
        n = leaf.GetNumberOfPoints()
        if name in by_name:
            pts = by_name[name]
            check(n == len(pts), f"GLB {name}: {n} points, its mesh file has {len(pts)}")
            got = vtk_to_numpy(leaf.GetPoints().GetData()).astype(float)
            want = (m[:3, :3] @ pts.T).T + m[:3, 3]
            check(got.shape == want.shape and np.allclose(got, want, atol=1e-6),
                  f"GLB {name}: not at its mesh file's place in metres, +Y up")
        colour = mat["pbrMetallicRoughness"]["baseColorFactor"]
        if "COLOR_0" in prim["attributes"]:
            check(colour[:3] == [1, 1, 1], f"GLB {name}: vertex colours under a coloured material (glTF multiplies them)")
        check("extensionsUsed" not in j or j["extensionsUsed"], "GLB: an empty extensionsUsed")
    return names


def check_validator(meshes, node_modules):
    env = dict(os.environ, NODE_PATH=str(node_modules))
    out = subprocess.run(["node", str(ROOT / "tests/review/validate_gltf.js"), str(meshes / "scene.glb")],
                         capture_output=True, text=True, env=env, check=False)
    if not check(out.returncode == 0, f"gltf-validator did not run: {out.stderr.strip()}"):
        return
    issues = json.loads(out.stdout)["issues"]
    errors = [m for m in issues["messages"] if m["severity"] == 0]
    check(issues["numErrors"] == 0, f"gltf-validator: {issues['numErrors']} errors, first {errors[:3]}")
    print(f"gltf-validator: {issues['numErrors']} errors, {issues['numWarnings']} warnings")


# ---------------------------------------------------------------------------------------------
# Pixels


def colour_mask(img, colours, tol=26, lo=0.7):
    """Pixels that are one of `colours` (RGB in [0, 1]) shaded by a factor in [lo, 1]."""
    rgb = img[..., :3].astype(float)
    hit = np.zeros(rgb.shape[:2], bool)
    for c in colours:
        c = np.array(c) * 255
        s = np.clip((rgb @ c) / max(c @ c, 1e-9), lo, 1.0)
        hit |= np.abs(rgb - s[..., None] * c).max(axis=-1) <= tol
    return hit


STAGES = {
    "bronchoscope": [BRONCHOSCOPE],
    "tube": [TUBE],
    "needle": [needle_at_risk(w / 10) for w in range(11)],
    "target": [TARGET],
}


def read_png(path):
    import skimage.io  # noqa: PLC0415

    return skimage.io.imread(path)


def check_images(ws):
    report = json.loads((ws / "meshes/manifest.json").read_text())["report"]
    panels = report.get("review_panels", {})
    check(len(panels) > 0, "the export's manifest lists no review panels")
    for plan, boxes in sorted(panels.items()):
        img = read_png(ws / "qc/review" / f"{plan}.png")
        check(len(boxes) >= 2, f"{plan}: {len(boxes)} 3D panels")
        for k, (x, y, w, h) in enumerate(boxes):
            panel = img[y:y + h, x:x + w]
            counts = {s: int(colour_mask(panel, cs).sum()) for s, cs in STAGES.items()}
            print(f"{plan} 3D panel {k + 1}: " + ", ".join(f"{s} {n}" for s, n in counts.items()))
            for s, n in counts.items():
                check(n >= 200, f"{plan}.png 3D panel {k + 1}: {s} covers {n} pixels (< 200)")


def check_pages(ws, chromium):
    from chromium import load  # noqa: PLC0415 (tests/review/chromium.py)

    review = ws / "qc/review"
    pages = sorted(p for p in review.glob("*.html") if p.name != "index.html")
    found = sorted(p.stem for p in review.glob("*.png") if not p.name.endswith(".page.png"))
    check(set(found) <= {p.stem for p in pages}, f"plans without a review page: {set(found) - {p.stem for p in pages}}")
    index = review / "index.html"
    if check(index.exists(), "qc/review/index.html missing"):
        errors, _, _ = load(index, ready_expr="document.readyState === 'complete'", chromium=chromium)
        check(not errors, f"index.html: console errors {errors[:3]}")
        text = index.read_text()
        for p in pages:
            check(f'href="{p.name}"' in text, f"index.html does not link {p.name}")
        # One column per number, each named once; the margin's next to the status.
        heads = re.findall(r"<th>(.*?)</th>", text)
        check(len(heads) == len(set(heads)), f"index.html: a column is named twice: {heads}")
        check(heads[:2] == ["plan", "status"], f"index.html: the first columns are {heads[:2]}")
        if any(h.startswith("margin") for h in heads):
            check(heads[2].startswith("margin"), f"index.html: the margin is not next to the status: {heads}")
        # In an 1100 px window the page does not run off to the side: the table fits or scrolls
        # inside its box.
        fits = ("document.readyState === 'complete' && "
                "document.documentElement.scrollWidth <= window.innerWidth && "
                "document.querySelector('.table-box').getBoundingClientRect().right <= window.innerWidth")
        _, _, ready = load(index, width=1100, height=800, ready_expr=fits, timeout=15, chromium=chromium)
        check(ready, "index.html runs off an 1100 px window")
    for page in pages:
        # The phantom's plans come from its CT: each page draws the HU along the needle.
        svg = re.search(r'<svg id="hu-profile".*?points="([^"]*)"', page.read_text(), re.S)
        check(svg is not None and len(svg.group(1).split()) > 10,
              f"{page.name}: no HU profile of the needle (#hu-profile) with its points")
        errors, png, ready = load(page, chromium=chromium)
        check(ready, f"{page.name}: the page never said it was ready (window.lungplanReady)")
        check(not errors, f"{page.name}: console errors {errors[:3]}")
        with tempfile.NamedTemporaryFile(suffix=".png") as f:
            f.write(png)
            f.flush()
            img = read_png(f.name)
        view = img[:, : img.shape[1] - 340]  # the 3D view, left of the side panel
        counts = {s: int(colour_mask(view, cs, tol=12, lo=1.0).sum()) for s, cs in STAGES.items()}
        print(f"{page.name} screenshot: " + ", ".join(f"{s} {n}" for s, n in counts.items()))
        for s, n in counts.items():
            check(n >= 200, f"{page.name}: the screenshot's 3D view shows {n} pixels of the {s} (< 200)")


def check_slicer(ws):
    mrml = ws / "meshes/scene.mrml"
    if not check(mrml.exists(), f"{mrml} missing"):
        return
    try:
        root = ET.parse(mrml).getroot()
    except ET.ParseError as e:
        check(False, f"{mrml}: not well-formed XML: {e}")
        return
    named = set()
    for node in root.iter():
        for key in ("fileName", "FileName"):
            if key in node.attrib:
                path = (mrml.parent / node.attrib[key]).resolve()
                check(path.exists(), f"scene.mrml names {node.attrib[key]}, which does not exist")
                named.add(path)
    for f in sorted((ws / "meshes").glob("*.ply")):
        check(f.resolve() in named, f"scene.mrml does not load {f.name}")
    for f in sorted((ws / "meshes").glob("*.mrk.json")):
        check(f.resolve() in named, f"scene.mrml does not load {f.name}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("workspace", type=Path)
    ap.add_argument("--node-modules", type=Path, default=ROOT / "third_party/npm/node_modules")
    ap.add_argument("--chromium", default="chromium")
    ap.add_argument("--parts", default="meshes,gltf,images,pages,slicer")
    a = ap.parse_args()
    parts = set(a.parts.split(","))
    meshes = a.workspace / "meshes"
    objects_of = check_meshes(meshes) if parts & {"meshes", "gltf"} else {}
    if "meshes" in parts or "gltf" in parts:
        names = check_glb(meshes, objects_of) or []
        plans = sorted(p.stem for p in (a.workspace / "plans").glob("*.json") if p.name != "manifest.json")
        for plan in plans:
            if json.loads((a.workspace / "plans" / f"{plan}.json").read_text()).get("status") == "found":
                for stage in ("bronchoscope", "tube", "needle", "target"):
                    check(f"{plan}_{stage}" in names, f"GLB: no node {plan}_{stage}")
    if "gltf" in parts:
        check_validator(meshes, a.node_modules)
    if "images" in parts:
        check_images(a.workspace)
    if "pages" in parts:
        check_pages(a.workspace, a.chromium)
    if "slicer" in parts:
        check_slicer(a.workspace)
    for f in failures:
        print("FAIL:", f)
    print(f"review outputs: {len(failures)} failure(s)")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
