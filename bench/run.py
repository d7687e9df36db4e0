#!/usr/bin/python3
"""Speed benchmarks of lungplan beside its named peers, measured in one run on one machine.

    /usr/bin/python3 bench/run.py [--data ../shared/data]
        [--only edt,thinning,mesh,io,skeleton_process,stages,segmentation,plan_startup,demo,export]

Peers (Debian's python3-scipy and python3-skimage): scipy.ndimage.distance_transform_edt,
skimage.morphology.skeletonize (Lee's method in 3D), skimage.measure.marching_cubes, nibabel's
reading and writing of .nii.gz, and scikit-image's whole load-thin-save as a process. lungplan's
side is lungplan-bench (the same computation, after reading the same mask) and, for whole
stages, the wall time and peak memory its manifests record. Each figure is the best of
--repeats runs; peers and lungplan alternate so that machine load hits both.

Writes bench/results/speed.json and bench/results/speed.md.
"""

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def die(msg, code=2):
    print(f"run.py: {msg}", file=sys.stderr)
    sys.exit(code)


def best_of(n, fn):
    best = float("inf")
    for _ in range(n):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def load(path):
    import nibabel as nib
    img = nib.load(str(path))
    data = np.asarray(img.dataobj)
    return data, tuple(float(z) for z in img.header.get_zooms()[:3])


class Bench:
    def __init__(self, args):
        self.args = args
        self.bin = Path(args.bin).resolve()
        self.data = Path(args.data).resolve()
        self.rows = []

    def lungplan(self, what, path, extra=()):
        cmd = [str(self.bin / "lungplan-bench"), what, str(path), "--repeats", str(self.args.repeats),
               "--threads", str(self.args.threads), *extra]
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if p.returncode != 0:
            die(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr[-1500:]}", 1)
        return [json.loads(line) for line in p.stdout.splitlines() if line.startswith("{")]

    def add(self, name, input_name, peer_name, peer_s, ours_s, note=""):
        ratio = peer_s / ours_s if peer_s and ours_s else None
        self.rows.append({"benchmark": name, "input": input_name, "peer": peer_name, "peer_s": peer_s,
                          "lungplan_s": ours_s, "speed-up": ratio, "note": note})
        r = "n/a" if ratio is None else f"{ratio:.1f}x"
        print(f"[bench] {name} ({input_name}): {peer_name} {peer_s if peer_s is None else round(peer_s, 3)} s, "
              f"lungplan {round(ours_s, 3)} s, {r}", file=sys.stderr, flush=True)

    def p5(self, name):
        p = self.data / "med-mpd" / "Patient5" / name
        if not p.exists():
            die(f"--data {self.data}: no {p.relative_to(self.data)}", 3)
        return p

    def edt(self):
        from scipy import ndimage
        path = self.p5("pleuralBoundary.nii.gz")
        mask, zooms = load(path)
        ours = self.lungplan("edt", path)[0]["seconds"]
        # Distance to the nearest nonzero voxel, in mm, as lungplan-bench edt computes it.
        inv = mask == 0
        peer = best_of(self.args.repeats, lambda: ndimage.distance_transform_edt(inv, sampling=zooms))
        self.add("exact EDT", f"Med-MPD P5 pleuralBoundary {'x'.join(map(str, mask.shape))}",
                 "scipy.ndimage.distance_transform_edt", peer, ours)

    def thinning(self):
        from skimage.morphology import skeletonize
        try:
            from skimage.morphology import skeletonize_3d
        except ImportError:
            skeletonize_3d = None
        path = self.p5("bronchialTree.nii.gz")
        mask, _ = load(path)
        m = (mask > 0).astype(np.uint8)
        res = {r["bench"]: r["seconds"] for r in self.lungplan("thinning", path)}
        fn = (lambda: skeletonize_3d(m)) if skeletonize_3d else (lambda: skeletonize(m, method="lee"))
        peer = best_of(self.args.repeats, fn)
        self.add("3D thinning (Lee)", f"Med-MPD P5 bronchialTree {'x'.join(map(str, mask.shape))}",
                 "skimage skeletonize (Lee)", peer, res["thinning_lee"])
        self.add("3D thinning (default mode)", "Med-MPD P5 bronchialTree", "skimage skeletonize (Lee)", peer,
                 res["thinning_default"], "keeps even-width parts Lee erases")
        sk = self.lungplan("skeleton", path)[0]["seconds"]
        self.add("skeleton + reach stages' work", "Med-MPD P5 bronchialTree", None, None, sk,
                 "thinning, tree, pruning, cylinders, B, P; goal <= 2 s")

    def mesh(self):
        from skimage import measure
        total_peer = total_extract = total_full = 0.0
        for name, label in (("bronchialTree.nii.gz", "airways"), ("vessels.nii.gz", "vessels"),
                            ("pleuralBoundary.nii.gz", "lungs")):
            path = self.p5(name)
            mask, zooms = load(path)
            m = (mask > 0).astype(np.uint8)
            res = {r["bench"]: r for r in self.lungplan("mesh", path)}
            # The same job: the boundary surface of a binary mask at its resolution.
            pad = np.pad(m, 1)
            peer = best_of(self.args.repeats, lambda: measure.marching_cubes(pad, level=0.5, spacing=zooms))
            ext = res["mesh_extract"]["seconds"]
            full = res["mesh_extract_smooth_decimate"]["seconds"]
            total_peer += peer
            total_extract += ext
            total_full += full
            self.add(f"surface extraction, {label}", f"Med-MPD P5 {name}", "skimage marching_cubes", peer, ext,
                     f"{res['mesh_extract']['triangles']} triangles")
            self.add(f"surface + smoothing + decimation, {label}", f"Med-MPD P5 {name}", "skimage marching_cubes",
                     peer, full, f"{res['mesh_extract_smooth_decimate']['triangles']} triangles kept")
        self.add("surfaces, all three", "Med-MPD P5", "skimage marching_cubes", total_peer, total_extract, "extraction")
        self.add("meshes, all three, smoothed and decimated", "Med-MPD P5", "skimage marching_cubes", total_peer,
                 total_full, "goal <= 5 s")

    def io(self):
        """Reading and writing .nii.gz masks: lungplan's reader (libdeflate, parallel conversion) and
        writer (parallel libdeflate members) beside nibabel's, the reader of the Python tools."""
        import nibabel as nib
        tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-io-{os.getpid()}.nii.gz"
        for name in ("bronchialTree.nii.gz", "vessels.nii.gz", "pleuralBoundary.nii.gz"):
            path = self.p5(name)
            res = {r["bench"]: r for r in self.lungplan("io", path)}
            img = [None]

            def peer_read():
                img[0] = nib.load(str(path))
                np.asarray(img[0].dataobj)

            peer_r = best_of(self.args.repeats, peer_read)
            peer_w = best_of(self.args.repeats, lambda: nib.save(img[0], str(tmp)))
            tmp.unlink(missing_ok=True)
            self.add(f"read .nii.gz, {name}", f"Med-MPD P5 {name}", "nibabel load", peer_r, res["io_read"]["seconds"],
                     f"{res['io_read']['voxels']} voxels")
            self.add(f"write .nii.gz, {name}", f"Med-MPD P5 {name}", "nibabel save", peer_w, res["io_write"]["seconds"],
                     f"{res['io_write']['bytes']} bytes")

    def skeleton_process(self):
        """The whole process, as a user runs it: lungplan-skeleton --thinning lee (read, thin, build
        the tree, write) beside a Python script doing nibabel load, skimage's Lee thinning and
        nibabel save. Goal: at least 8x on Patients 1 and 5."""
        script = ("import sys, nibabel as nib, numpy as np\n"
                  "from skimage.morphology import skeletonize\n"
                  "img = nib.load(sys.argv[1]); m = np.asarray(img.dataobj) > 0\n"
                  "s = skeletonize(m.astype(np.uint8), method='lee').astype(np.uint8)\n"
                  "nib.save(nib.Nifti1Image(s, img.affine, img.header), sys.argv[2])\n")
        out = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-skel-{os.getpid()}"
        for patient in ("Patient1", "Patient5"):
            path = self.data / "med-mpd" / patient / "bronchialTree.nii.gz"
            if not path.exists():
                die(f"--data {self.data}: no {path.relative_to(self.data)}", 3)
            ours = best_of(self.args.repeats, lambda: self.run_ok(
                [str(self.bin / "lungplan-skeleton"), "--thinning", "lee", "--airways", str(path), "--out", str(out)]))
            peer = best_of(self.args.repeats, lambda: self.run_ok(
                ["/usr/bin/python3", "-c", script, str(path), str(out / "peer.nii.gz")]))
            self.add("whole process: read, thin (Lee), write", f"Med-MPD {patient} bronchialTree.nii.gz",
                     "python: nibabel + skimage skeletonize (Lee)", peer, ours,
                     "lungplan also builds and writes the airway tree; goal >= 8x")

    def export(self):
        """The whole lungplan-export on Med-MPD Patient5 (its masks, the nodule planned for 1 s):
        read the masks, every mesh in four formats, the GLB, the Slicer scene, the review sheet,
        the review page and, when Chromium is there, its screenshot."""
        ws = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-export-{os.getpid()}"
        cfg = self.p5_config(ws, "planner:\n  time_limit: 1\n  first_only: true\n")
        self.run_ok([str(self.bin / "lungplan"), "run", str(cfg), "--until", "plan", "-q"])
        for shot in (False, True):
            cfg.write_text(cfg.read_text().split("export:")[0] + f"export:\n  page_screenshot: {str(shot).lower()}\n")
            wall = best_of(self.args.repeats, lambda: self.run_ok(
                [str(self.bin / "lungplan"), "run", str(cfg), "--force", "export", "-q"]))
            man = json.loads((ws / "ws/meshes/manifest.json").read_text())
            self.add("whole lungplan-export" + (" with the page screenshot" if shot else ""),
                     "Med-MPD P5 (masks, 1 plan)", None, None, wall,
                     f"export stage {man['wall_time_s']:.1f} s, peak memory {man['peak_memory_bytes'] / 1e9:.2f} GB; "
                     f"{len(man['outputs'])} files")
        subprocess.run(["rm", "-rf", str(ws)])

    def p5_config(self, folder, extra):
        """folder/run.yaml: Med-MPD Patient5's masks (its nodule the target), workspace folder/ws,
        then `extra` (YAML)."""
        d = self.data / "med-mpd" / "Patient5"
        masks = {"airways": "bronchialTree", "vessels": "vessels", "lung": "pleuralBoundary",
                 "fissures": "fissures", "nodules": "nodule"}
        folder.mkdir(parents=True, exist_ok=True)
        cfg = folder / "run.yaml"
        cfg.write_text(f"workspace: {folder / 'ws'}\ninput:\n  masks:\n" +
                       "".join(f"    {k}: {d / (v + '.nii.gz')}\n" for k, v in masks.items()) + extra)
        return cfg

    def run_ok(self, cmd):
        p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if p.returncode != 0:
            die(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr[-1500:]}", 1)

    def stages(self):
        """Whole stages through the driver, from their manifests (wall time, peak memory)."""
        root = Path(__file__).resolve().parent.parent
        runs = [("configs/ricord.yaml", "segmentation", "RICORD chest CT, DICOM read + segmentation; goal <= 25 s")]
        for cfg, stage, note in runs:
            cfg_path = root / cfg
            p = subprocess.run([str(self.bin / "lungplan"), "run", str(cfg_path), "--force", stage, "--until", stage],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            if p.returncode != 0:
                die(f"lungplan run {cfg} failed ({p.returncode}): {p.stderr[-1500:]}", 1)
            ws = None
            for line in cfg_path.read_text().splitlines():
                if line.startswith("workspace:"):
                    ws = (cfg_path.parent / line.split(":", 1)[1].strip()).resolve()
            man = json.loads((ws / stage / "manifest.json").read_text())
            self.add(f"stage {stage}", cfg, None, None, man["wall_time_s"],
                     f"{note}; peak memory {man['peak_memory_bytes'] / 1e9:.2f} GB")
        for preset, goal in (("small", 2), ("full", 20)):
            out = Path("/tmp") / f"lungplan-bench-phantom-{os.getpid()}-{preset}"
            t = time.perf_counter()
            p = subprocess.run([str(self.bin / "lungplan-phantom"), "--out", str(out), "--preset", preset],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            wall = time.perf_counter() - t
            subprocess.run(["rm", "-rf", str(out)])
            if p.returncode != 0:
                die(f"lungplan-phantom failed: {p.stderr[-1500:]}", 1)
            self.add(f"phantom ({preset})", "lungplan-phantom", None, None, wall, f"generate and write; goal <= {goal} s")

    def segmentation(self):
        """lungplan-segment on a CT rendered from Med-MPD Patient5's masks (bench/render_ct.py,
        85.7 M voxels; rendered once into $TMPDIR and reused): wall time and peak memory from the
        stage's manifest. Goal: within 60 s and 3 GB."""
        tmp = Path(os.environ.get("TMPDIR", "/tmp"))
        ct = tmp / "lungplan-bench-p5-rendered-ct.nii.gz"
        if not ct.exists():
            self.run_ok(["/usr/bin/python3", str(Path(__file__).resolve().parent / "render_ct.py"),
                         str(self.data / "med-mpd" / "Patient5"), str(ct)])
        out = tmp / f"bench-segment-{os.getpid()}"
        best = None
        for _ in range(self.args.repeats):
            self.run_ok([str(self.bin / "lungplan-segment"), "--ct", str(ct), "--out", str(out)])
            man = json.loads((out / "manifest.json").read_text())
            if best is None or man["wall_time_s"] < best["wall_time_s"]:
                best = man
        subprocess.run(["rm", "-rf", str(out)])
        self.add("stage segmentation", "CT rendered from Med-MPD P5 (512 x 390 x 429)", None, None,
                 best["wall_time_s"], f"goal <= 60 s and 3 GB; peak memory {best['peak_memory_bytes'] / 1e9:.2f} GB")

    def plan_startup(self):
        """lungplan-plan on Med-MPD Patient5's masks (its nodule, --time-limit 1), on a workspace
        whose reach stage stored the distance fields, beside the same run with reach/fields moved
        away (every field and the risk map built or read in the process, as before issue 22); and a
        target outside the volume. Goals: at most 3 s with the fields, an invalid target within 2 s."""
        tmp = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-plan-{os.getpid()}"
        cfg = self.p5_config(tmp, "threads: 2\nplanner:\n  time_limit: 1\n")
        self.run_ok([str(self.bin / "lungplan"), "run", str(cfg), "--until", "reach", "-q"])
        plan = [str(self.bin / "lungplan-plan"), "--config", str(cfg), "--time-limit", "1"]
        fields, away = tmp / "ws/reach/fields", tmp / "fields-away"
        with_fields = without = float("inf")
        peak = {}
        manifest = tmp / "ws/plans/manifest.json"
        for _ in range(self.args.repeats):  # alternating, so that machine load hits both
            with_fields = min(with_fields, best_of(1, lambda: self.run_ok(plan)))
            peak["with"] = json.loads(manifest.read_text())["peak_memory_bytes"]
            fields.rename(away)
            without = min(without, best_of(1, lambda: self.run_ok(plan)))
            peak["without"] = json.loads(manifest.read_text())["peak_memory_bytes"]
            away.rename(fields)
        self.add("lungplan-plan, one target, --time-limit 1", "Med-MPD P5 masks, reach fields stored",
                 "the same without reach/fields (built in the process)", without, with_fields,
                 f"goal <= 3 s; peak memory {peak['with'] / 1e9:.2f} GB with the fields, "
                 f"{peak['without'] / 1e9:.2f} GB without")

        def invalid():
            p = subprocess.run(plan + ["--target", "0,0,9999"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            if p.returncode != 3:
                die(f"an invalid target gave exit {p.returncode}, not 3: {p.stderr[-800:]}", 1)
        self.add("lungplan-plan, a target outside the volume", "Med-MPD P5 masks", None, None,
                 best_of(self.args.repeats, invalid), "goal <= 2 s; exit 3")
        subprocess.run(["rm", "-rf", str(tmp)])

    def demo(self):
        """The README's first command from an empty workspace (the phantom through every stage),
        with each stage's wall time from its manifest. Goal: within 45 s."""
        root = Path(__file__).resolve().parent.parent
        ws = Path(os.environ.get("TMPDIR", "/tmp")) / f"bench-demo-{os.getpid()}"
        best, stages = float("inf"), {}
        for _ in range(self.args.repeats):
            subprocess.run(["rm", "-rf", str(ws)])
            t = time.perf_counter()
            self.run_ok([str(self.bin / "lungplan"), "run", str(root / "configs/demo.yaml"), "--workspace", str(ws), "-q"])
            wall = time.perf_counter() - t
            if wall < best:
                best = wall
                stages = {d.name: json.loads((d / "manifest.json").read_text())["wall_time_s"]
                          for d in sorted(ws.iterdir()) if (d / "manifest.json").exists()}
        subprocess.run(["rm", "-rf", str(ws)])
        order = ["phantom", "segmentation", "skeleton", "reach", "plans", "meshes"]
        parts = ", ".join(f"{k} {stages[k]:.1f} s" for k in order if k in stages)
        self.add("demo: lungplan run configs/demo.yaml", "phantom, every stage, empty workspace", None, None, best,
                 f"goal <= 45 s; {parts}")

    def write(self):
        out = Path(self.args.out)
        out.mkdir(parents=True, exist_ok=True)
        meta = {"date": time.strftime("%Y-%m-%d %H:%M"), "cpus": os.cpu_count(), "threads": self.args.threads,
                "repeats": self.args.repeats}
        (out / "speed.json").write_text(json.dumps({"meta": meta, "rows": self.rows}, indent=2) + "\n")
        md = [f"# Speed, lungplan beside its peers ({meta['date']}, {meta['cpus']} cores, best of {meta['repeats']})", "",
              "| benchmark | input | peer | peer (s) | lungplan (s) | speed-up | note |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
        for r in self.rows:
            peer = "-" if r["peer_s"] is None else f"{r['peer_s']:.3f}"
            up = "-" if r["speed-up"] is None else f"{r['speed-up']:.1f}x"
            md.append(f"| {r['benchmark']} | {r['input']} | {r['peer'] or '-'} | {peer} | {r['lungplan_s']:.3f} | {up} | "
                      f"{r['note']} |")
        md += ["", "Generated by `bench/run.py`; raw figures in `speed.json`."]
        (out / "speed.md").write_text("\n".join(md) + "\n")
        print(f"run.py: {out / 'speed.md'}", file=sys.stderr)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", default=os.environ.get("LUNGPLAN_DATA", "../shared/data"),
                    help="the shared data folder (default $LUNGPLAN_DATA or ../shared/data)")
    ap.add_argument("--bin", default="build/bin", help="lungplan executables (default build/bin)")
    ap.add_argument("--out", default="bench/results", help="results folder (default bench/results)")
    ap.add_argument("--repeats", type=int, default=1, help="best of this many runs (default 1)")
    ap.add_argument("--threads", type=int, default=0, help="lungplan threads, 0 = all cores (default)")
    ap.add_argument("--only", default="edt,thinning,mesh,io,skeleton_process,stages", help="comma-separated subset")
    args = ap.parse_args()
    if args.repeats < 1:
        die("--repeats must be at least 1")
    if not (Path(args.bin) / "lungplan-bench").exists():
        die(f"--bin {args.bin}: no lungplan-bench; build first (scripts/setup)", 3)
    b = Bench(args)
    for part in [p.strip() for p in args.only.split(",") if p.strip()]:
        if not hasattr(b, part) or part in ("write", "run_ok", "add", "lungplan", "p5", "p5_config"):
            die(f"--only: unknown part '{part}'")
        getattr(b, part)()
    b.write()


if __name__ == "__main__":
    main()
