#!/usr/bin/python3
"""Golden artifacts: the small phantom through every stage with one thread and fixed seeds, each
artifact's content reduced to a digest and compared with tests/golden/phantom.json.

    /usr/bin/python3 tests/golden/check.py --bin build/bin --work build/test-tmp/golden [--update]

What is pinned, per file of every stage folder (manifests and the lock aside, which hold times):
- NIfTI volumes (.nii.gz): the SHA-256 of the decompressed bytes (header and voxels), so that a
  change of compressor alone does not count as a change of content;
- JSON: the SHA-256 of the document re-serialized with sorted keys after removing every member
  that measures time (keys ending in _s that name a time, in _ms, or in _at);
- CSV: the same with the timing columns removed;
- everything else (meshes, PNG, GLB): the SHA-256 of the bytes.
A refactoring must leave every digest as it is. --update rewrites the golden file after a change
that is meant to alter results; say why in the commit. Files carry their provenance (tool version,
stage, settings), so a new project version is such a change.

Each stage's fingerprint (its manifest's: the tool and algorithm versions, its settings and
inputs, the fingerprints of the stages before it) is pinned beside the digests. A user's
workspace goes stale exactly when that fingerprint changes, so when a stage's digests change while
its fingerprint did not, the check fails and --update refuses, naming the stage: bump its
algorithm version (its library's kAlgorithmVersion), and workspaces made by the older code go
stale for users.

The sweep and forward runs change only the planner: they start from copies of the backward run's
stage folders before plan, which they must find fresh (with --only they run every stage).

Besides the digests: nibabel (the reader of the Python tools) reads every volume written, and each
NIfTI volume, plan file and JSON artifact says in its provenance the stage whose folder it is in.
"""

import argparse
import csv
import gzip
import hashlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
GOLDEN = HERE / "phantom.json"

# The runs pinned: name -> (config text, extra lungplan arguments). Each runs in its own
# workspace. One thread and fixed seeds: the guide's rule that they replay a run exactly.
BASE = """workspace: ws
threads: 1
input:
  phantom: {seed: 3, preset: small}
export:
  page_screenshot: false   # a browser's pixels are not pinned; tests/review checks the pages
planner:
  time_limit: 30
  seed: 7
  first_only: true
"""
RUNS = {
    "backward": BASE,
    # A target low in the left lung that the trees do not reach in 50 iterations: the tube sweep runs
    # (iterations, not seconds, decide when) and finds the plan (in 47 ms here).
    "sweep": BASE + "  sweep_after_iterations: 50\ntargets:\n  points: [[50, 45, -85]]\n",
    # The forward baseline stops on iterations (one start of 20000), not on the clock: its time
    # limit is far above the 1 s that takes here and the 30 s it takes under the sanitizers.
    "forward": BASE.replace("time_limit: 30", "time_limit: 900") +
    "  planner: forward\n  iteration_limit: 20000\n  forward_start_timeout: 3600\n",
}
RUN_STAGES = {"backward": None, "sweep": "plan", "forward": "plan"}
# The runs that change only the planner start from the backward run's stages before plan (copied;
# the same settings), and must find them fresh: their digests are still compared, and one-thread
# runs of those stages under the sanitizers take most of a minute each. Which stages those are, and
# which folders each stage writes, come from the tool's own stage table (`lungplan stages --json`).
# Both filled by main() from the table:
SHARED_STAGES = []  # the stages before plan, in run order
FOLDER_STAGE = {}  # the stage that writes each folder (workspace-relative: "plans", "qc/skeleton")
SHARED_FOLDERS = []  # the folders of the stages before plan


def read_stage_table(bin_dir):
    table = subprocess.run([str(bin_dir / "lungplan"), "stages", "--json"], capture_output=True, text=True, check=True)
    stages = json.loads(table.stdout)["stages"]
    names = [st["name"] for st in stages]
    SHARED_STAGES.extend(names[: names.index("plan")])
    FOLDER_STAGE.update({f: st["name"] for st in stages for f in st["folders"]})
    SHARED_FOLDERS.extend(f for st in stages if st["name"] in SHARED_STAGES for f in st["folders"])


def is_timing(key):
    return ("time" in key and key.endswith("_s")) or key.endswith("_ms") or key.endswith("_at")


def strip(value):
    if isinstance(value, dict):
        return {k: strip(v) for k, v in value.items() if not is_timing(k)}
    if isinstance(value, list):
        return [strip(v) for v in value]
    return value


def digest(path):
    data = path.read_bytes()
    name = path.name
    if name.endswith(".nii.gz"):
        data = gzip.decompress(data)
    elif name.endswith(".json"):
        data = json.dumps(strip(json.loads(data)), sort_keys=True).encode()
    elif name.endswith(".csv"):
        rows = list(csv.reader(io.StringIO(data.decode())))
        keep = [i for i, h in enumerate(rows[0]) if not is_timing(h)] if rows else []
        data = "\n".join(",".join(r[i] for i in keep if i < len(r)) for r in rows).encode()
    return hashlib.sha256(data).hexdigest()


def provenance_problems(ws):
    """What is wrong with the provenance the artifacts carry, and nibabel's reading of the volumes."""
    import nibabel

    problems = []
    for p in sorted(ws.rglob("*")):
        rel = p.relative_to(ws)
        stage = stage_of(rel)
        if not p.is_file() or stage is None or p.name == "manifest.json" or rel.parts[0] == "qc":
            continue
        origin = None
        if p.name.endswith(".nii.gz"):
            img = nibabel.load(str(p))
            if img.get_fdata().size != 0 and img.shape != img.dataobj.shape:
                problems.append(f"{rel}: nibabel reads a shape other than the header's")
            comments = [e for e in img.header.extensions if e.get_code() == 6]
            origin = json.loads(comments[0].get_content().rstrip(b"\0")) if comments else None
        elif p.suffix == ".json" and not p.name.endswith(".mrk.json"):
            origin = json.loads(p.read_text()).get("provenance")
        else:
            continue
        if origin is None:
            problems.append(f"{rel}: carries no provenance")
        elif origin.get("stage") != stage or origin.get("tool") != "lungplan" or not origin.get("settings"):
            problems.append(f"{rel}: provenance {json.dumps(origin)[:200]} does not name stage {stage}")
    return problems


def stage_of(rel):
    parts = Path(rel).parts
    return FOLDER_STAGE.get("/".join(parts[:2])) or FOLDER_STAGE.get(parts[0])


def stage_fingerprints(ws):
    """{stage: [fingerprint, algorithm version]} from the workspace's manifests."""
    out = {}
    for m in ws.glob("**/manifest.json"):
        j = json.loads(m.read_text())
        if j.get("format") == "lungplan.manifest/1":
            out[j["stage"]] = [j["fingerprint"], j.get("algorithm", 0)]
    return out


def unbumped(changed, now, pinned):
    """The (run, stage) pairs whose digests changed while the stage's fingerprint did not."""
    return sorted((run, stage) for run, stage in changed
                  if stage and stage in now.get(run, {}) and pinned.get(run, {}).get(stage, [None])[0] == now[run][stage][0])


def digests(ws):
    out = {}
    for p in sorted(ws.rglob("*")):
        if p.is_file() and p.name not in ("manifest.json", ".lock"):
            out[str(p.relative_to(ws))] = digest(p)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True, type=Path)
    ap.add_argument("--work", required=True, type=Path)
    ap.add_argument("--update", action="store_true")
    ap.add_argument("--only", choices=sorted(RUNS))
    args = ap.parse_args()
    args.bin = args.bin.resolve()
    read_stage_table(args.bin)
    got = {}
    fingerprints = {}
    bad_provenance = 0
    for name, text in RUNS.items():
        if args.only and name != args.only:
            continue
        d = args.work / name
        shutil.rmtree(d, ignore_errors=True)
        d.mkdir(parents=True)
        (d / "run.yaml").write_text(text)
        shared = RUN_STAGES[name] == "plan" and "backward" in got
        if shared:
            for rel in SHARED_FOLDERS:
                shutil.copytree(args.work / "backward" / "ws" / rel, d / "ws" / rel)
        cmd = [str(args.bin / "lungplan"), "run", "run.yaml", "--json"]
        if RUN_STAGES[name]:
            cmd += ["--until", RUN_STAGES[name]]
        r = subprocess.run(cmd, cwd=d, capture_output=True, text=True, timeout=600)
        if r.returncode not in (0, 4):
            print(f"FAIL {name}: lungplan exited {r.returncode}\n{r.stderr[-3000:]}")
            return 1
        summary = json.loads(r.stdout.strip().splitlines()[-1])  # `lungplan run --json`
        if shared and not set(SHARED_STAGES) <= set(summary["skipped"]):
            print(f"FAIL {name}: the stages copied from the backward run were not fresh\n{r.stderr[-2000:]}")
            return 1
        got[name] = digests(d / "ws")
        fingerprints[name] = stage_fingerprints(d / "ws")
        for problem in provenance_problems(d / "ws"):
            print(f"FAIL {name}/{problem}")
            bad_provenance += 1
    if bad_provenance:
        print(f"{bad_provenance} artifacts with a missing or wrong provenance")
        return 1
    want = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    pinned = want.get("fingerprints", {})
    failed = 0
    changed = set()
    for name, files in got.items():
        expected = want.get(name, {})
        for rel in sorted(set(files) | set(expected)):
            a, b = expected.get(rel), files.get(rel)
            if a != b:
                failed += 1
                changed.add((name, stage_of(rel)))
                what = "new" if a is None else "missing" if b is None else "changed"
                if not args.update:
                    print(f"FAIL {name}/{rel}: {what}")
        print(f"{name}: {len(files)} artifacts compared")
    forgotten = unbumped(changed, fingerprints, pinned)
    for run, stage in forgotten:
        print(f"FAIL {run}: stage {stage}'s artifacts changed but its fingerprint did not (algorithm version "
              f"{fingerprints[run][stage][1]}, the same settings and inputs): bump kAlgorithmVersion in the {stage} "
              f"stage's library (or in the stage before it whose code changed), so that workspaces made before go stale")
    if args.update:
        if forgotten:
            print("not updated: a stage's artifacts changed under the same fingerprint")
            return 1
        want.update(got)
        want.pop("algorithms", None)
        want["fingerprints"] = {**pinned, **fingerprints}
        GOLDEN.write_text(json.dumps(want, indent=1, sort_keys=True) + "\n")
        print(f"wrote {GOLDEN}: {sum(len(v) for v in got.values())} artifacts")
        return 0
    print(f"{failed} differences")
    return 1 if failed or forgotten else 0


if __name__ == "__main__":
    sys.exit(main())
