#!/usr/bin/python3
"""Hostile inputs and faults, each made here and thrown at the real executables.

    /usr/bin/python3 tests/hostile/run.py --bin build/bin --work build/test-tmp/hostile [--only NAME]

Every case checks the exit code, that the message names the file, key or field at fault, and that
nothing outside the workspace (or already in it) was touched. The volume cases go through
`lungplan-skeleton --airways FILE --out DIR`, the quickest tool that reads a mask; the run cases
through `lungplan run` on the small phantom prepared once. A failed check prints at once, a passed
one only with --verbose; each group ends with its count and time, and the run with every failure
again and the line 'N passed, N failed' (so that a log cut to its first and last lines still shows
what failed).
"""

import argparse
import gzip
import json
import os
import resource
import shutil
import socket
import signal
import struct
import subprocess
import sys
import time
import traceback
import zlib
from pathlib import Path

import nibabel as nib
import numpy as np

RESULTS = []
VERBOSE = False
# Set by scripts/sanitize: the executables run under ASan, slower and larger, so the checks of
# time and memory are left out (everything else holds).
SANITIZED = os.environ.get("LUNGPLAN_SANITIZED") == "1"


def check(name, ok, detail=""):
    RESULTS.append((name, bool(ok), "" if ok else str(detail)))
    if VERBOSE or not ok:
        print(f"{'ok  ' if ok else 'FAIL'} {name}" + ("" if ok else f": {detail}"), flush=True)


def run(args, timeout=120, cwd=None):
    """Runs a command; returns (exit code, stdout, stderr, seconds, peak RSS in MB)."""
    t0 = time.time()
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd, text=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        return None, out, err + f"\n(timed out after {timeout} s)", time.time() - t0, 0.0
    # The child's own peak RSS (ru_maxrss of RUSAGE_CHILDREN is the largest child so far).
    return p.returncode, out, err, time.time() - t0, 0.0


def run_measured(args, timeout=60):
    """As run(), with the child's own peak memory from wait4."""
    t0 = time.time()
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = t0 + timeout
    while True:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.time() > deadline:
            p.kill()
            pid, status, usage = os.wait4(p.pid, 0)
            return None, "", "timed out", time.time() - t0, usage.ru_maxrss / 1024
        time.sleep(0.01)
    out, err = p.stdout.read(), p.stderr.read()
    code = os.waitstatus_to_exitcode(status)
    return code, out, err, time.time() - t0, usage.ru_maxrss / 1024


def tree_snapshot(root):
    """Every path below root with its size and mtime (to see that nothing was touched)."""
    snap = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            try:
                st = p.lstat()
                snap[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns)
            except FileNotFoundError:
                pass
    return snap


# ---- volumes ------------------------------------------------------------------------------------
def airway_mask():
    """A small airway: a trachea that splits in two, 1 mm voxels."""
    m = np.zeros((32, 32, 48), np.uint8)
    z, y, x = np.meshgrid(np.arange(48), np.arange(32), np.arange(32), indexing="ij")
    z, y, x = z.transpose(2, 1, 0), y.transpose(2, 1, 0), x.transpose(2, 1, 0)
    m[((x - 16) ** 2 + (y - 16) ** 2 <= 9) & (z >= 24)] = 1
    for side in (-1, 1):
        cx = 16 + side * (24 - z) * 0.4
        m[((x - cx) ** 2 + (y - 16) ** 2 <= 4) & (z < 25) & (z > 4)] = 1
    return m


def nifti_bytes(data, affine=None, endian="<"):
    hdr = nib.Nifti1Header(endianness=endian)
    img = nib.Nifti1Image(data.astype(data.dtype.newbyteorder(endian)), affine if affine is not None else np.diag([-1.0, -1, 1, 1]), hdr)
    img.set_sform(img.affine, 1)
    img.set_qform(img.affine, 1)
    return img.to_bytes()


def patch(raw, offset, fmt, *values, endian="<"):
    b = bytearray(raw)
    struct.pack_into(endian + fmt, b, offset, *values)
    return bytes(b)


def skeleton_case(work, name, file_bytes, suffix, expect_code, expect_words, gz=True, timeout=60, measure=False):
    d = work / "volumes" / name
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    f = d / f"airways{suffix}"
    f.write_bytes(gzip.compress(file_bytes) if gz and suffix.endswith(".gz") else file_bytes)
    return skeleton_run(d, f, name, expect_code, expect_words, timeout, measure)


def skeleton_run(d, f, name, expect_code, expect_words, timeout=60, measure=False):
    out = d / "out"
    before = tree_snapshot(d)
    args = [str(BIN / "lungplan-skeleton"), "--airways", str(f), "--out", str(out)]
    code, so, se, secs, rss = (run_measured(args, timeout) if measure else run(args, timeout))
    msg = se.strip().splitlines()[-1] if se.strip() else ""
    words_ok = all(w.lower() in se.lower() for w in expect_words)
    wrote = [p for p in (out.iterdir() if out.exists() else []) if not p.name.startswith(".")]
    check(f"volume/{name}: exit {expect_code}", code == expect_code, f"exit {code}; {se[-600:]}")
    if expect_code != 0:
        check(f"volume/{name}: message names {expect_words}", words_ok, msg)
        check(f"volume/{name}: no artifact written", not any(p.name.endswith((".nii.gz", ".json")) for p in wrote), str(wrote))
        after = tree_snapshot(d)
        check(f"volume/{name}: input untouched", all(after.get(k) == v for k, v in before.items()), "")
    return code, se, secs, rss


def volume_cases(work):
    m = airway_mask()
    good = nifti_bytes(m)
    # A valid file reads, and the same mask stored big-endian (int16) gives the same skeleton.
    code, _, _, _ = skeleton_case(work, "valid", good, ".nii.gz", 0, [])
    code_be, _, _, _ = skeleton_case(work, "valid_big_endian", nifti_bytes(m.astype(np.int16), endian=">"), ".nii", 0, [], gz=False)
    if code == 0 and code_be == 0:
        a = np.asarray(nib.load(work / "volumes/valid/out/skeleton.nii.gz").dataobj)
        b = np.asarray(nib.load(work / "volumes/valid_big_endian/out/skeleton.nii.gz").dataobj)
        check("volume/big_endian: same skeleton as little-endian", a.shape == b.shape and (a == b).all(),
              f"{int((a != b).sum())} voxels differ")
    # NaN and Inf in the sform (ITK aborted on these).
    srow_x = 280
    for label, v in (("nan", float("nan")), ("inf", float("inf"))):
        skeleton_case(work, f"sform_{label}", patch(good, srow_x, "f", v), ".nii.gz", 3, ["airways.nii.gz", "srow_x"])
    # A NaN qform origin (was read as 0).
    qoffset_x = 268
    skeleton_case(work, "qform_origin_nan", patch(good, qoffset_x, "f", float("nan")), ".nii.gz", 3, ["airways.nii.gz", "qoffset_x"])
    # vox_offset inside the header (the mask was read shifted).
    vox_offset = 108
    for v in (0.0, 100.0):
        skeleton_case(work, f"vox_offset_{int(v)}", patch(good, vox_offset, "f", v), ".nii.gz", 3, ["airways.nii.gz", "vox_offset"])
    # A garbage magic (was read as Analyze).
    skeleton_case(work, "garbage_magic", patch(good, 344, "4s", b"zz9\0"), ".nii.gz", 3, ["airways.nii.gz", "magic"])
    # Voxel sizes of 1e30 and 1e-30 mm.
    pixdim1 = 80
    for v in (1e30, 1e-30):
        skeleton_case(work, f"spacing_{v:g}", patch(good, pixdim1, "f", v), ".nii.gz", 3, ["airways.nii.gz", "pixdim"])
    # gzip: a wrong CRC-32, a wrong length, a flipped byte in the compressed data.
    gz = bytearray(gzip.compress(good))
    bad_crc = bytearray(gz)
    bad_crc[-8] ^= 0xFF
    skeleton_case(work, "gzip_crc", bytes(bad_crc), ".nii.gz", 3, ["airways.nii.gz", "gzip"], gz=False)
    bad_len = bytearray(gz)
    bad_len[-1] ^= 0x01
    skeleton_case(work, "gzip_length", bytes(bad_len), ".nii.gz", 3, ["airways.nii.gz"], gz=False)
    flipped = bytearray(gz)
    flipped[len(flipped) // 2] ^= 0x10
    skeleton_case(work, "gzip_flipped_byte", bytes(flipped), ".nii.gz", 3, ["airways.nii.gz"], gz=False)
    # A truncated big-endian file (40 % of the voxels missing).
    be = nifti_bytes(m.astype(np.int16), endian=">")
    cut = 352 + int((len(be) - 352) * 0.6)
    skeleton_case(work, "truncated_big_endian", be[:cut], ".nii", 3, ["airways.nii", "truncated"], gz=False)
    skeleton_case(work, "truncated_little_endian", good[:cut], ".nii", 3, ["airways.nii", "truncated"], gz=False)
    skeleton_case(work, "empty_file", b"", ".nii.gz", 3, ["airways.nii.gz"], gz=False)
    # A header bomb: 4e9 voxels claimed in a file of a few kB; refused before allocating.
    bomb = patch(good, 40, "8h", 3, 2000, 2000, 1000, 1, 1, 1, 1)
    bomb = bomb[:352] + bytes(4096)
    code, se, secs, rss = skeleton_case(work, "header_bomb", bomb, ".nii.gz", 3, ["airways.nii.gz", "voxels"], measure=True)
    if SANITIZED:
        print("     (sanitized build: the header bomb's time and memory are not judged)", flush=True)
    else:
        check("volume/header_bomb: within 1 s", secs < 1.0, f"{secs:.2f} s")
        check("volume/header_bomb: peak memory under 100 MB", 0 < rss < 100, f"{rss:.0f} MB")
    print(f"     header bomb: exit {code} in {secs:.2f} s, peak {rss:.0f} MB", flush=True)
    # A FIFO where a file is expected (a reader would wait for ever).
    d = work / "volumes" / "fifo"
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    os.mkfifo(d / "airways.nii.gz")
    skeleton_run(d, d / "airways.nii.gz", "fifo", 3, ["airways.nii.gz", "not a regular file"], timeout=20)


# ---- runs ---------------------------------------------------------------------------------------
def write(path, text):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


SMALL = "input:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 1\n  first_only: true\n"


def prepared(work):
    """The small phantom run through reach, once per run of this script (a workspace left by an
    earlier build is brought up to date: its fresh stages are skipped); each case copies it."""
    base = work / "base"
    if base not in PREPARED:
        cfg = write(base / "run.yaml", "workspace: ws\n" + SMALL)
        code, _, err, _, _ = run([str(BIN / "lungplan"), "run", str(cfg), "--until", "reach"], timeout=600)
        if code != 0:
            raise SystemExit(f"hostile: preparing the small phantom failed ({code}):\n{err[-2000:]}")
        PREPARED.add(base)
    return base


PREPARED = set()


def case_dir(work, name):
    base = prepared(work)
    # The earlier cases are checked and done: their folders go, so that the copies (110 MB each,
    # the reach fields) do not pile up to gigabytes and fill the disk (CI's sanitized run did).
    shutil.rmtree(work / "runs", ignore_errors=True)
    d = work / "runs" / name
    d.mkdir(parents=True)
    shutil.copytree(base / "ws", d / "ws", symlinks=True)
    return d


def run_case(work, name, config_text, expect_code, expect_words, targets=None, args=(), timeout=300, prepare=None):
    d = case_dir(work, name)
    if targets is not None:
        write(d / "targets.csv", targets)
    if prepare is not None:
        prepare(d)
    cfg = write(d / "run.yaml", config_text)
    outside = work / "runs"  # everything beside this case's folder
    before_out = tree_snapshot(outside)
    before_ws = tree_snapshot(d / "ws")
    code, so, se, _, _ = run([str(BIN / "lungplan"), "run", str(cfg), *args], timeout=timeout)
    check(f"run/{name}: exit {expect_code}", code == expect_code, f"exit {code}; {se[-800:]}")
    check(f"run/{name}: message names {expect_words}", all(w.lower() in se.lower() for w in expect_words), se[-400:])
    # Nothing outside this case's folder, and nothing already in its workspace, was touched.
    after_out = tree_snapshot(outside)
    foreign = [k for k in set(after_out) ^ set(before_out) if not k.startswith(name + "/") and k != name]
    check(f"run/{name}: nothing written outside its folder", not foreign, str(foreign[:5]))
    if expect_code != 0:
        after_ws = tree_snapshot(d / "ws")
        changed = [k for k, v in before_ws.items() if after_ws.get(k) != v and k != ".lock"]
        check(f"run/{name}: workspace untouched", not changed, str(changed[:5]))
    return d, code, se


def run_cases(work):
    ws_cfg = "workspace: ws\n" + SMALL
    targets_cfg = ws_cfg + "targets:\n  file: targets.csv\n"
    row = "-20,10,30"
    # Target ids that would name a file elsewhere, twice, or a name the stage writes.
    for name, ident, words in (("id_parent", "../../x", ["line 2", "../../x"]),
                               ("id_absolute", "/tmp/lungplan-hostile-x", ["line 2", "/tmp/lungplan-hostile-x"]),
                               ("id_manifest", "manifest", ["line 2", "manifest"]),
                               ("id_summary", "summary", ["line 2", "summary"]),
                               ("id_dot", ".hidden", ["line 2", ".hidden"])):
        run_case(work, name, targets_cfg, 2, words, targets=f"id,x,y,z\n{ident},{row}\n")
    check("run/id_absolute: no file at the absolute path", not Path("/tmp/lungplan-hostile-x.json").exists())
    run_case(work, "id_duplicate", targets_cfg, 2, ["line 3", "twice"], targets=f"id,x,y,z\na,{row}\na,{row}\n")
    # The workspace: the root, a file.
    run_case(work, "workspace_root", "workspace: /\n" + SMALL, 2, ["workspace", "root"])
    d = case_dir(work, "workspace_file")
    write(d / "afile", "x")
    cfg = write(d / "run.yaml", "workspace: afile\n" + SMALL)
    code, _, se, _, _ = run([str(BIN / "lungplan"), "run", str(cfg)])
    check("run/workspace_file: exit 2", code == 2, f"exit {code}; {se[-400:]}")
    check("run/workspace_file: message names it", "afile" in se and "not a folder" in se, se[-300:])
    check("run/workspace_file: the file is kept", (d / "afile").read_text() == "x")
    # Masks kept inside the workspace's segmentation/: refused, and kept.
    d = case_dir(work, "masks_in_workspace")
    seg = d / "ws/segmentation"
    cfg = write(d / "run.yaml", "workspace: ws\ninput:\n  masks:\n    airways: ws/segmentation/airways.nii.gz\n"
                                "    lung: ws/segmentation/lungs.nii.gz\n")
    before = (seg / "airways.nii.gz").read_bytes()
    code, _, se, _, _ = run([str(BIN / "lungplan"), "run", str(cfg)])
    check("run/masks_in_workspace: exit 2", code == 2, f"exit {code}; {se[-400:]}")
    check("run/masks_in_workspace: message names the input", "airways.nii.gz" in se and "inside the workspace" in se, se[-300:])
    check("run/masks_in_workspace: the mask is kept", (seg / "airways.nii.gz").exists() and (seg / "airways.nii.gz").read_bytes() == before)
    # YAML: a key given twice, a complex key.
    run_case(work, "yaml_duplicate_key", ws_cfg + "planner:\n  time_limit: 2\n", 2, ["planner", "twice"])
    run_case(work, "yaml_complex_key", ws_cfg + "? [a, b]\n: 1\n", 2, ["run.yaml", "plain name"])
    # A goal tolerance beyond its range, or for a planner that has none (SMALL ends in planner:).
    run_case(work, "goal_tolerance_wide", ws_cfg + "  goal_tolerance_mm: 9\n", 2,
             ["planner.goal_tolerance_mm", "9"])
    run_case(work, "goal_tolerance_backward", ws_cfg + "  goal_tolerance_mm: 1\n", 2,
             ["planner.goal_tolerance_mm", "needle_only"])
    # The margin cost without time for the margin.
    run_case(work, "margin_cost_no_time", ws_cfg + "  cost: margin\n  margin_time_limit: 0\n", 2,
             ["planner.cost margin", "planner.margin_time_limit"])
    # The bronchoscope's bend: zero, negative, or tighter than the scope's own radius.
    for name, value, words in (("bend_zero", "0", ["robot.bronchoscope_min_radius_mm", "0"]),
                               ("bend_negative", "-10", ["robot.bronchoscope_min_radius_mm", "-10"]),
                               ("bend_below_radius", "2", ["robot.bronchoscope_min_radius_mm", "below the bronchoscope's radius", "3"])):
        run_case(work, name, ws_cfg + f"robot:\n  bronchoscope_min_radius_mm: {value}\n", 2, words)


def trust_cases(work):
    """What lungplan must never lose or trust wrongly: a user's file in a stage folder, an artifact
    edited by hand, a stage made by another algorithm version, and NRRD/MetaImage headers that
    claim more voxels than their files hold."""
    ws_cfg = "workspace: ws\n" + SMALL
    # A user's files in stage folders: refused before any stage runs, even when forced; kept.
    run_case(work, "user_file", ws_cfg, 2, ["segmentation/notes.txt", "did not write", "move them out", "another workspace"],
             args=("--force", "segmentation"), prepare=lambda d: write(d / "ws/segmentation/notes.txt", "mine"))
    run_case(work, "user_mesh", ws_cfg, 2, ["meshes/liver.stl", "did not write"],
             prepare=lambda d: write(d / "ws/meshes/liver.stl", "solid liver\nendsolid liver\n"))

    def edit_airways(d):
        f = d / "ws/segmentation/airways.nii.gz"
        img = nib.load(str(f))
        a = np.asarray(img.dataobj).copy()
        a[tuple(np.argwhere(a > 0)[0])] = 0
        nib.save(nib.Nifti1Image(a, img.affine, img.header), str(f))

    # A mask edited by hand: a run stops naming it and both ways on, the edit kept.
    run_case(work, "hand_edit", ws_cfg, 2, ["segmentation/airways.nii.gz", "edited by hand", "lungplan adopt",
                                            "--force segmentation"], prepare=edit_airways)
    # adopt: a file no stage wrote (2), an edit that is no volume (3), both naming the file.
    d = case_dir(work, "adopt_foreign")
    write(d / "elsewhere.nii.gz", "x")
    before = tree_snapshot(d)
    code, _, se, _, _ = run([str(BIN / "lungplan"), "adopt", str(d / "elsewhere.nii.gz")])
    check("run/adopt_foreign: exit 2", code == 2, f"exit {code}; {se[-400:]}")
    check("run/adopt_foreign: names the file", "elsewhere.nii.gz" in se and "not an artifact" in se, se[-300:])
    check("run/adopt_foreign: nothing touched", tree_snapshot(d) == before)
    d = case_dir(work, "adopt_broken")
    write(d / "ws/segmentation/airways.nii.gz", "not a volume")
    code, _, se, _, _ = run([str(BIN / "lungplan"), "adopt", str(d / "ws/segmentation/airways.nii.gz")])
    check("run/adopt_broken: exit 3", code == 3, f"exit {code}; {se[-400:]}")
    check("run/adopt_broken: names the file", "airways.nii.gz" in se, se[-300:])
    check("run/adopt_broken: nothing recorded", "edited_by_hand" not in (d / "ws/segmentation/manifest.json").read_text())

    # A stage made by another algorithm version: it and the stages after it rerun, saying why.
    def other_version(d):
        m = d / "ws/skeleton/manifest.json"
        j = json.loads(m.read_text())
        j["algorithm"] = 7
        m.write_text(json.dumps(j))

    d, code, se = run_case(work, "algorithm_version", ws_cfg, 0, ["[skeleton] stale: algorithm 2, the workspace has 7"],
                           args=("--until", "reach"), prepare=other_version)
    # Fresh, so not rerun: its manifest is still the one copied from the prepared workspace.
    kept = (d / "ws/segmentation/manifest.json").read_bytes() == (work / "base/ws/segmentation/manifest.json").read_bytes()
    check("run/algorithm_version: the segmentation stays", kept, se[-400:])

    # NRRD and MetaImage headers claiming 1.9e9 short voxels (under the 2e9 cap) in files of a few
    # hundred bytes, the data inline or detached: exit 3 naming the file and both sizes, before
    # anything is allocated.
    claim = "1000 1000 1900"
    tiny_gz = gzip.compress(bytes(100))
    bombs = {
        "nrrd_gzip": ("airways.nrrd", f"NRRD0004\ntype: short\ndimension: 3\nsizes: {claim}\nencoding: gzip\n\n".encode()
                      + tiny_gz, {}),
        "nrrd_raw": ("airways.nrrd", f"NRRD0004\ntype: short\ndimension: 3\nsizes: {claim}\nencoding: raw\n\n".encode()
                     + bytes(100), {}),
        "nhdr_detached": ("airways.nhdr", f"NRRD0004\ntype: short\ndimension: 3\nsizes: {claim}\nencoding: raw\n"
                          "data file: airways.raw\n".encode(), {"airways.raw": bytes(100)}),
        "mha_raw": ("airways.mha", f"ObjectType = Image\nNDims = 3\nDimSize = {claim}\nElementType = MET_SHORT\n"
                    "ElementDataFile = LOCAL\n".encode() + bytes(100), {}),
        "mha_compressed": ("airways.mha", f"ObjectType = Image\nNDims = 3\nDimSize = {claim}\nElementType = MET_SHORT\n"
                           f"CompressedData = True\nCompressedDataSize = {len(tiny_gz)}\nElementDataFile = LOCAL\n".encode()
                           + tiny_gz, {}),
        "mhd_detached": ("airways.mhd", f"ObjectType = Image\nNDims = 3\nDimSize = {claim}\nElementType = MET_SHORT\n"
                         "ElementDataFile = airways.raw\n".encode(), {"airways.raw": bytes(100)}),
    }
    for name, (fname, data, extra) in bombs.items():
        d = work / "volumes" / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        (d / fname).write_bytes(data)
        for n, b in extra.items():
            (d / n).write_bytes(b)
        code, se, secs, rss = skeleton_run(d, d / fname, name, 3, [fname, "3800000000 bytes"], measure=True)
        if not SANITIZED:
            check(f"volume/{name}: within 1 s", secs < 1.0, f"{secs:.2f} s")
            check(f"volume/{name}: peak memory under 200 MB", 0 < rss < 200, f"{rss:.0f} MB")
        print(f"     {name}: exit {code} in {secs:.2f} s, peak {rss:.0f} MB", flush=True)


def verify_cases(work):
    base = prepared(work)
    d = case_dir(work, "verify")
    cfg = write(d / "run.yaml", "workspace: ws\n" + SMALL)
    code, _, se, _, _ = run([str(BIN / "lungplan"), "run", str(cfg), "--until", "plan"], timeout=600)
    plans = sorted(p for p in (d / "ws/plans").glob("*.json") if p.name != "manifest.json")
    found = [p for p in plans if json.loads(p.read_text()).get("status") == "found"]
    if code != 0 or not found:
        check("verify: a plan to tamper with", False, f"exit {code}; {se[-400:]}")
        return
    plan = json.loads(found[0].read_text())
    v = BIN / "lungplan-verify"
    code, out, _, _, _ = run([str(v), "--workspace", str(d / "ws"), str(found[0])])
    check("verify/untouched: valid", code == 0, out[-300:])

    def tampered(name, edit, words, expect=3):
        j = json.loads(json.dumps(plan))
        edit(j)
        f = write(d / f"{name}.json", json.dumps(j) if not isinstance(j, str) else j)
        code, out, err, _, _ = run([str(v), "--workspace", str(d / "ws"), str(f)])
        check(f"verify/{name}: exit {expect}", code == expect, f"exit {code}; {out[-300:]}{err[-300:]}")
        check(f"verify/{name}: says why", all(w in out + err for w in words), (out + err)[-300:])

    tampered("loosened_tube_angle", lambda j: j["robot"].update(tube_max_angle_deg=179), ["INVALID", "tube_max_angle_deg"])
    tampered("negative_diameter", lambda j: j["robot"].update(needle_diameter_mm=-1), ["INVALID", "needle_diameter_mm"])
    tampered("status_missing", lambda j: j.pop("status"), ["INVALID", "status"])
    tampered("status_odd", lambda j: j.update(status="Found"), ["INVALID", "status"])
    # A goal tolerance claimed by a full plan, or one wider than 5 mm: a broken file.
    tampered("tolerance_full_plan", lambda j: j["constraints"].update(goal_tolerance_mm=1),
             ["INVALID", "goal_tolerance_mm", "needle-only"])
    tampered("tolerance_wide", lambda j: j["constraints"].update(needle_only=True, goal_tolerance_mm=50),
             ["INVALID", "goal_tolerance_mm", "between 0 and 5"])
    # A robustness margin is only what its witnesses back: a claim beyond them is refused, a margin
    # without witnesses is said to be unverified (the plan itself valid).
    tampered("margin_overclaimed", lambda j: j["details"]["margin"].update(direction_deg=15),
             ["INVALID", "claims direction_deg = 15 but its witnesses support", "no witness for direction"])
    tampered("margin_unwitnessed", lambda j: j["details"]["margin"].pop("witnesses"),
             ["valid", "margin verified: unverified (no witnesses)"], expect=0)
    f = write(d / "not_a_plan.json", json.dumps({"hello": 1}))
    code, out, err, _, _ = run([str(v), "--workspace", str(d / "ws"), str(f)])
    check("verify/not_a_plan: exit 3", code == 3, f"exit {code}; {out}{err}")
    check("verify/not_a_plan: says so", "not a plan" in out + err, out + err)
    export_cases(work, d)


def export_cases(work, planned):
    """lungplan-export on a workspace whose plans/ holds a file that does not parse, or no plan at
    all: exit 3 naming the file or folder, and nothing written."""
    def exported(name, edit, words):
        d = work / "runs" / name
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(planned / "ws", d / "ws", symlinks=True)
        shutil.rmtree(d / "ws/meshes", ignore_errors=True)
        shutil.rmtree(d / "ws/qc/review", ignore_errors=True)
        edit(d / "ws/plans")
        before = tree_snapshot(d / "ws")
        code, _, err, _, _ = run([str(BIN / "lungplan-export"), "--workspace", str(d / "ws")], timeout=300)
        check(f"export/{name}: exit 3", code == 3, f"exit {code}; {err[-400:]}")
        check(f"export/{name}: names {words}", all(w in err for w in words), err[-400:])
        after = tree_snapshot(d / "ws")
        # The stage's (empty) output folders may appear; no file may.
        added = sorted(k for k in set(after) - set(before) - {".lock"} if (d / "ws" / k).is_file())
        check(f"export/{name}: no file written", not added, str(added[:5]))

    exported("export_plan_not_json", lambda plans: write(plans / "broken.json", '{"format": "lungplan.plan/1", '),
             ["broken.json"])
    exported("export_plan_wrong_format", lambda plans: write(plans / "other.json", json.dumps({"format": "x/1"})),
             ["other.json", "not a plan"])

    def no_plans(plans):
        for p in plans.glob("*.json"):
            if p.name != "manifest.json":
                p.unlink()

    exported("export_no_plans", no_plans, ["no plan files", "plans"])

    # OpenIGTLink: a bad endpoint, a workspace without plans or without a folder, a bad port, a
    # port in use; each refused with its code before anything listens or is written.
    d = work / "runs" / "igtl"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(planned / "ws", d / "ws", symlinks=True)
    no_plans(d / "ws/plans")
    before = tree_snapshot(planned / "ws")
    lp = str(BIN / "lungplan")
    held = socket.socket()
    held.bind(("127.0.0.1", 0))
    held.listen(1)
    busy = str(held.getsockname()[1])
    for name, args, want, words in [
            ("export_igtl_not_endpoint", [str(BIN / "lungplan-export"), "--workspace", str(planned / "ws"), "--igtl",
                                          "localhost:http"], 2, ["--igtl", "localhost:http", "HOST:PORT"]),
            ("igtl_serve_no_plans", [lp, "igtl-serve", "--workspace", str(d / "ws"), "--port", "0"], 3,
             ["no plan files"]),
            ("igtl_serve_no_workspace", [lp, "igtl-serve", "--workspace", str(d / "nothing"), "--port", "0"], 3,
             ["no workspace", "nothing"]),
            ("igtl_serve_bad_port", [lp, "igtl-serve", "--workspace", str(planned / "ws"), "--port", "70000"], 2,
             ["--port", "70000"]),
            ("igtl_serve_port_in_use", [lp, "igtl-serve", "--workspace", str(planned / "ws"), "--port", busy], 1,
             ["could not listen", busy])]:
        code, _, err, _, _ = run(args, timeout=60)
        check(f"export/{name}: exit {want}", code == want, f"exit {code}; {err[-400:]}")
        check(f"export/{name}: names {words}", all(w in err for w in words), err[-400:])
    held.close()
    check("export/igtl: the planned workspace untouched", tree_snapshot(planned / "ws") == before)


def fault_cases(work):
    # Two runs on one workspace: the second is refused, naming the holder.
    d = case_dir(work, "lock")
    cfg = write(d / "run.yaml", "workspace: ws\n" + SMALL)
    first = subprocess.Popen([str(BIN / "lungplan"), "run", str(cfg), "--force", "plan"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    code, _, se, _, _ = run([str(BIN / "lungplan"), "run", str(cfg), "--force", "plan"])
    check("fault/lock: second run exit 2", code == 2, f"exit {code}; {se[-300:]}")
    check("fault/lock: names the holder", "in use by" in se and f"pid {first.pid}" in se, se[-300:])
    first.communicate(timeout=300)
    check("fault/lock: the first run finished", first.returncode == 0, str(first.returncode))
    # SIGINT and SIGTERM in the middle of a stage: exit 130 / 143, a line saying so, no temporary
    # file left, and the next run does the stage again.
    for sig, expect in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        name = signal.Signals(sig).name.lower()
        d = case_dir(work, name)
        cfg = write(d / "run.yaml", "workspace: ws\n" + SMALL.replace("time_limit: 1", "time_limit: 5").replace(
            "first_only: true", "first_only: false"))
        p = subprocess.Popen([str(BIN / "lungplan"), "run", str(cfg), "--force", "plan"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        time.sleep(2.5)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        check(f"fault/{name}: exit {expect}", p.returncode == expect, f"exit {p.returncode}; {err[-300:]}")
        check(f"fault/{name}: says the stage was interrupted", "interrupted" in err and "stage 'plan'" in err, err[-300:])
        temps = [k for k in tree_snapshot(d / "ws") if ".tmp-" in k]
        check(f"fault/{name}: no temporary file left", not temps, str(temps))
        status = run([str(BIN / "lungplan"), "status", str(cfg)])[1]
        check(f"fault/{name}: the plan stage reads as not fresh", "plan: missing" in status, status[-300:])


def disk_cases(work):
    """A full disk during the export (a tmpfs just larger than the workspace), and a read-only
    plans/ (as the user nobody: root writes anywhere). Both need root; skipped, saying so, without."""
    if os.geteuid() != 0:
        print("skip disk cases: they need root (mount, setpriv)", flush=True)
        return
    # Full disk.
    d = case_dir(work, "disk_full")
    mnt = d / "small"
    mnt.mkdir()
    used = sum(p.stat().st_size for p in (d / "ws").rglob("*") if p.is_file())
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={used + 512 * 1024}", "tmpfs", str(mnt)]).returncode != 0:
        print("skip disk_full: cannot mount a tmpfs here", flush=True)
    else:
        try:
            shutil.copytree(d / "ws", mnt / "ws", symlinks=True)
            cfg = write(mnt / "run.yaml", "workspace: ws\n" + SMALL)
            code, _, se, _, _ = run([str(BIN / "lungplan"), "run", str(cfg)], timeout=600)
            check("disk/full: exit 3", code == 3, f"exit {code}; {se[-400:]}")
            check("disk/full: names the stage and the write", "stage '" in se and ("cannot" in se or "No space" in se), se[-400:])
            temps = [k for k in tree_snapshot(mnt / "ws") if ".tmp-" in k]
            check("disk/full: no temporary file left", not temps, str(temps[:5]))
        finally:
            subprocess.run(["umount", str(mnt)])
    # A read-only plans/: found out before planning, not after the time limit.
    if not shutil.which("setpriv"):
        print("skip read-only plans/: no setpriv", flush=True)
        return
    d = case_dir(work, "plans_read_only")
    cfg = write(d / "run.yaml", "workspace: ws\n" + SMALL.replace("time_limit: 1", "time_limit: 10").replace(
        "first_only: true", "first_only: false"))
    (d / "ws/plans").mkdir(exist_ok=True)
    subprocess.run(["chown", "-R", "65534:65534", str(d)])
    os.chmod(d / "ws/plans", 0o555)
    code, _, se, secs, _ = run(["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups", str(BIN / "lungplan"), "run",
                                str(cfg), "--force", "plan"], timeout=300)
    check("disk/plans_read_only: exit 3", code == 3, f"exit {code}; {se[-400:]}")
    check("disk/plans_read_only: names the folder", "plans" in se and "cannot" in se, se[-300:])
    if not SANITIZED:
        check("disk/plans_read_only: before planning (under 10 s)", secs < 10, f"{secs:.1f} s")
    os.chmod(d / "ws/plans", 0o755)


def cohort_case(work, name, text, words, files=None):
    """A broken cohort config: exit 2 naming the entry, before anything is written or submitted."""
    d = work / "cohort" / name
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    for rel, content in (files or {}).items():
        write(d / rel, content)
    cfg = write(d / "cohort.yaml", text)
    before = tree_snapshot(d)
    code, _, se, _, _ = run([str(BIN / "lungplan"), "cohort", str(cfg)], timeout=60)
    check(f"cohort/{name}: exit 2", code == 2, f"exit {code}; {se[-800:]}")
    check(f"cohort/{name}: message names {words}", all(w.lower() in se.lower() for w in words), se[-600:])
    check(f"cohort/{name}: nothing written, no job run", tree_snapshot(d) == before,
          str(set(tree_snapshot(d)) ^ set(before)))


def cohort_cases(work):
    ph = "    input: {phantom: {preset: small}}\n"
    one = "output: out\nscans:\n  - id: p1\n" + ph + "    targets: {atlas: {spacing_mm: 20}}\n"
    cohort_case(work, "scan_path_missing", "output: out\nscans:\n  - id: p9\n    input: {masks: {airways: none.nii.gz}}\n"
                "    targets: {atlas: {}}\n", ["scans[0]", "id p9", "input.masks.airways", "no such file", "none.nii.gz"])
    cohort_case(work, "robot_key_unknown", one + "robots:\n  thin: {needle_max_lenght_mm: 150}\n",
                ["robots.thin", "robot.needle_max_lenght_mm", "did you mean", "line 7"])
    cohort_case(work, "robot_key_not_robot", one + "robots:\n  fast: {time_limit: 3}\n", ["robots.fast", "robot.time_limit"])
    cohort_case(work, "robot_value_range", one + "robots:\n  big: {bronchoscope_diameter_mm: 100}\n",
                ["robots.big", "robot.bronchoscope_diameter_mm", "20"])
    cohort_case(work, "robot_bend_below_radius", one + "robots:\n  stiff: {bronchoscope_min_radius_mm: 1}\n",
                ["robots.stiff", "robot.bronchoscope_min_radius_mm", "below the bronchoscope's radius"])
    cohort_case(work, "targets_file_empty", "output: out\nscans:\n  - id: p1\n" + ph + "    targets: {file: t.csv}\n",
                ["scans[0]", "targets.file", "empty"], files={"t.csv": "id,x,y,z\n"})
    cohort_case(work, "targets_file_missing", "output: out\nscans:\n  - id: p1\n" + ph + "    targets: {file: t.csv}\n",
                ["scans[0]", "targets.file", "no such file"])
    cohort_case(work, "targets_nodules_none", "output: out\nscans:\n  - id: p1\n    input: {masks: {airways: a.nii.gz}}\n"
                "    targets: {nodules: true}\n", ["scans[0]", "targets.nodules", "empty"], files={"a.nii.gz": "x"})
    cohort_case(work, "targets_two_kinds", "output: out\nscans:\n  - id: p1\n" + ph +
                "    targets: {nodules: true, atlas: {}}\n", ["scans[0]", "exactly one of file, nodules and atlas"])
    cohort_case(work, "atlas_spacing_range", one.replace("spacing_mm: 20", "spacing_mm: 0.5"), ["scans[0]", "spacing_mm"])
    cohort_case(work, "top_key_unknown", one + "shard_sise: 10\n", ["shard_sise", "did you mean 'shard_size'"])
    cohort_case(work, "planner_key_unknown", one + "planner: {time_limt: 3}\n", ["planner.time_limt", "time_limit"])
    cohort_case(work, "scan_id_twice", one + "  - id: p1\n" + ph + "    targets: {atlas: {}}\n", ["scans[1]", "twice"])
    cohort_case(work, "scan_id_path", one.replace("id: p1", "id: ../p1"), ["scans[0]", "../p1", "folder"])
    cohort_case(work, "scans_empty", "output: out\nscans: []\n", ["scans", "at least one"])
    cohort_case(work, "output_missing", one.replace("output: out\n", ""), ["output", "required"])
    # Rules between keys, checked for every scan and robot before the first job (not inside it).
    cohort_case(work, "planner_rule", one + "planner: {cost: margin, margin_time_limit: 0}\n",
                ["scans[0]", "robot paper", "planner.cost margin", "planner.margin_time_limit"])
    cohort_case(work, "segmentation_rule", one + "segmentation: {vessels: {min_scale_mm: 3, max_scale_mm: 1}}\n",
                ["scans[0]", "robot paper", "segmentation.vessels.min_scale_mm"])
    cohort_case(work, "needle_only", one + "planner: {planner: needle_only, start_pose: p.txt}\n",
                ["needle_only"], files={"p.txt": "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"})


def data_dir():
    """The real data as LUNGPLAN_DATA says (relative: to the folder ctest was started from, then the
    source tree), or None when unset; a name that is set but not found stops the run."""
    d = os.environ.get("LUNGPLAN_DATA")
    if not d:
        return None
    here = Path(__file__).resolve().parents[2]
    for base in ([Path(d)] if Path(d).is_absolute() else [Path(os.environ.get("PWD", ".")) / d, here / d]):
        if base.is_dir():
            return base.resolve()
    raise SystemExit(f"hostile: LUNGPLAN_DATA is set to {d!r} but no such folder was found")


def dicom_cases(work):
    """DICOM folders as scanners and archives write them, built from the RICORD series with pydicom:
    a second, thicker series (the thinner is read), two equally thin series (refused, listing them;
    input.series picks one), a missing slice and uneven steps (refused naming the gap;
    input.dicom_resample mends them), a scout, a DICOMDIR, a structured report and a text file
    (skipped), no CT series, and a gantry tilt (refused). Each through `lungplan-segment --ct DIR
    --list-series` (headers only), the missing slice also through `lungplan run`."""
    data = data_dir()
    src = data / "ricord-chest-ct/dicom" if data else None
    if not src or not src.is_dir():
        print("skip dicom: LUNGPLAN_DATA (the RICORD series) is not set", flush=True)
        return
    import pydicom
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    originals = sorted(src.glob("*.dcm"))

    def folder(name):
        d = work / "dicom" / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        return d

    def link_all(d, skip=()):
        for f in originals:
            if f.name not in skip:
                (d / f.name).symlink_to(f)

    def series_copy(d, files, prefix, description, edit=None):
        uid = generate_uid()
        for i, f in enumerate(files):
            ds = pydicom.dcmread(f)
            ds.SeriesInstanceUID = uid
            ds.SeriesDescription = description
            ds.SOPInstanceUID = generate_uid()
            ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
            if edit:
                edit(ds, i)
            ds.save_as(d / f"{prefix}-{i:03d}.dcm")
        return uid

    def listed(name, d, code, words, args=()):
        before = tree_snapshot(d)
        c, out, err, _, _ = run([str(BIN / "lungplan-segment"), "--ct", str(d), "--list-series", *args])
        check(f"dicom/{name}: exit {code}", c == code, f"exit {c}; {err[-600:]}")
        check(f"dicom/{name}: says {words}", all(w in out + err for w in words), (out + err)[-800:])
        check(f"dicom/{name}: the folder untouched", tree_snapshot(d) == before)
        return out + err

    thin_uid = str(pydicom.dcmread(originals[0], stop_before_pixels=True).SeriesInstanceUID)
    # A thicker reconstruction beside the thin one: the thin one is read, saying why.
    d = folder("two_series")
    link_all(d)
    series_copy(d, originals[::2], "thick", "CHEST 2.5 MM", lambda ds, i: setattr(ds, "SliceThickness", 2.5))
    listed("two_series", d, 0, [f"read: {thin_uid}", "thinnest complete axial CT series (1.25 mm", "the next is 2.50 mm"])
    # Two equally thin series (another kernel): refused with both listed; input.series picks one.
    d = folder("two_equal")
    link_all(d)
    lung_uid = series_copy(d, originals, "lung", "CHEST LUNG", lambda ds, i: setattr(ds, "ConvolutionKernel", "LUNG"))
    listed("two_equal", d, 3, ["equally thin", "input.series", thin_uid, lung_uid, "CHEST LUNG"])
    listed("two_equal_named", d, 0, [f"read: {lung_uid}", "named by input.series"], args=("--series", "CHEST LUNG"))
    listed("two_equal_by_uid", d, 0, [f"read: {thin_uid}"], args=("--series", thin_uid))
    listed("series_unknown", d, 3, ["no series has the UID or description 'CHEST BONE'"], args=("--series", "CHEST BONE"))
    # A slice removed: refused, naming the gap and the files round it; resampled when asked.
    d = folder("missing_slice")
    link_all(d, skip=("1-128.dcm",))
    listed("missing_slice", d, 3, ["1 slice(s) missing between 1-129.dcm", "1-127.dcm", "a step of 2.50 mm",
                                   "steps 1.25 mm", "input.dicom_resample"])
    listed("missing_slice_resampled", d, 0, ["resampled onto even steps", "1 slice(s) missing"],
           args=("--dicom-resample",))
    cfg = write(d.parent / "missing_slice.yaml", f"workspace: missing_slice_ws\ninput:\n  ct: {d}\n")
    c, _, err, secs, _ = run([str(BIN / "lungplan"), "run", str(cfg)])
    check("dicom/missing_slice_run: exit 3", c == 3, f"exit {c}; {err[-400:]}")
    check("dicom/missing_slice_run: names the gap", "1 slice(s) missing between 1-129.dcm" in err, err[-400:])
    check("dicom/missing_slice_run: no mask written",
          not list((d.parent / "missing_slice_ws").glob("segmentation/*.nii.gz")))
    # Uneven steps: the upper half 0.4 mm higher.
    d = folder("uneven")
    series_copy(d, originals[:40], "u", "UNEVEN",
                lambda ds, i: setattr(ds, "ImagePositionPatient",
                                      [ds.ImagePositionPatient[0], ds.ImagePositionPatient[1],
                                       float(ds.ImagePositionPatient[2]) + (0.4 if i < 20 else 0.0)]))
    listed("uneven", d, 3, ["uneven spacing between", "a step of 1.65 mm", "input.dicom_resample"])
    # A scout, a DICOMDIR, a structured report and a text file beside the series: skipped.
    d = folder("extras")
    link_all(d)
    series_copy(d, originals[:1], "scout", "TOPOGRAM",
                lambda ds, i: (setattr(ds, "ImageType", ["ORIGINAL", "PRIMARY", "LOCALIZER"]),
                               setattr(ds, "ImageOrientationPatient", [1, 0, 0, 0, 0, -1])))

    def plain(sop_class, path, **fields):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = sop_class
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        for k, v in fields.items():
            setattr(ds, k, v)
        ds.is_little_endian, ds.is_implicit_VR = True, False
        ds.save_as(path, write_like_original=False)

    plain("1.2.840.10008.1.3.10", d / "DICOMDIR", FileSetID="LUNGPLAN")
    plain("1.2.840.10008.5.1.4.1.1.88.11", d / "report.dcm", SOPClassUID="1.2.840.10008.5.1.4.1.1.88.11",
          SOPInstanceUID=generate_uid(), Modality="SR", SeriesInstanceUID=generate_uid())
    write(d / "README.txt", "exported by the PACS\n")
    listed("extras", d, 0, [f"read: {thin_uid}", "DICOMDIR: a DICOMDIR", "report.dcm: not an image slice",
                            "README.txt: not a DICOM file", "TOPOGRAM", "a localizer"])
    # No CT series: refused, saying so.
    d = folder("no_ct")
    series_copy(d, originals[:20], "mr", "NOT CT", lambda ds, i: setattr(ds, "Modality", "MR"))
    listed("no_ct", d, 3, ["no series in it is a CT", "NOT CT"])
    # A gantry tilt of 15 degrees (each slice shifted forward with its height): refused, saying so.
    d = folder("tilt")
    z0 = float(pydicom.dcmread(originals[0], stop_before_pixels=True).ImagePositionPatient[2])
    series_copy(d, originals[:20], "t", "TILTED",
                lambda ds, i: setattr(ds, "ImagePositionPatient",
                                      [ds.ImagePositionPatient[0],
                                       float(ds.ImagePositionPatient[1]) + (float(ds.ImagePositionPatient[2]) - z0) * 0.26795,
                                       ds.ImagePositionPatient[2]]))
    listed("tilt", d, 3, ["gantry tilt of 15.00 deg", "TILTED"])


def masks_cases(work):
    """lungplan-phantom --from-masks on broken expert-mask folders: exit 3 naming the file or the
    problem, and no CT written."""
    air = airway_mask()
    lung = np.zeros_like(air)
    lung[2:13, 4:28, 2:40] = 1
    lung[20:31, 4:28, 2:40] = 1
    good = {"bronchialTree": air, "pleuralBoundary": lung, "vessels": np.zeros_like(air), "fissures": np.zeros_like(air)}

    def case(name, files, expect_words, raw=None):
        d = work / "masks" / name
        shutil.rmtree(d, ignore_errors=True)
        (d / "in").mkdir(parents=True)
        for stem, m in files.items():
            (d / "in" / f"{stem}.nii.gz").write_bytes(gzip.compress(nifti_bytes(m)))
        for stem, b in (raw or {}).items():
            (d / "in" / f"{stem}.nii.gz").write_bytes(b)
        code, _, se, _, _ = run([str(BIN / "lungplan-phantom"), "--from-masks", str(d / "in"), "--out", str(d / "out")])
        check(f"masks/{name}: exit 3", code == 3, f"exit {code}; {se[-600:]}")
        check(f"masks/{name}: message names {expect_words}", all(w.lower() in se.lower() for w in expect_words), se[-300:])
        check(f"masks/{name}: no CT written", not (d / "out" / "ct.nii.gz").exists(), "")

    case("fissures_missing", {k: v for k, v in good.items() if k != "fissures"}, ["fissures.nii.gz", "missing"])
    whole = gzip.compress(nifti_bytes(lung))
    case("lung_truncated", {k: v for k, v in good.items() if k != "pleuralBoundary"}, ["pleuralBoundary.nii.gz"],
         raw={"pleuralBoundary": whole[: len(whole) // 2]})
    case("fissures_divide_nothing", good, ["fissures.nii.gz", "do not divide"])


def main():
    global BIN, VERBOSE
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default="build/bin")
    ap.add_argument("--work", default="build/test-tmp/hostile")
    ap.add_argument("--only", default="", help="volumes, masks, dicom, runs, trust, verify, faults, disk or cohort")
    ap.add_argument("--verbose", action="store_true", help="print the passed checks too")
    a = ap.parse_args()
    BIN = Path(a.bin).resolve()
    VERBOSE = a.verbose
    work = Path(a.work).resolve()
    work.mkdir(parents=True, exist_ok=True)
    groups = {"volumes": volume_cases, "masks": masks_cases, "dicom": dicom_cases, "runs": run_cases, "trust": trust_cases,
              "verify": verify_cases, "faults": fault_cases, "disk": disk_cases, "cohort": cohort_cases}
    for name, fn in groups.items():
        if not a.only or a.only == name:
            first, t0 = len(RESULTS), time.time()
            try:
                fn(work)
            except Exception:  # a case that raised: the other groups still run, and the trace is kept
                check(f"{name}: the group ran to its end", False, traceback.format_exc())
            bad = sum(1 for r in RESULTS[first:] if not r[1])
            print(f"{name}: {len(RESULTS) - first - bad} passed, {bad} failed in {time.time() - t0:.1f} s", flush=True)
    failures = [r for r in RESULTS if not r[1]]
    for name, _, detail in failures:
        print(f"FAIL {name}: {detail[-300:]}")
    print(f"{len(RESULTS) - len(failures)} passed, {len(failures)} failed")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
