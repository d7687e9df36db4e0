#!/usr/bin/python3
"""Misses certified out of reach end at once; every other target's result is unchanged.

    /usr/bin/python3 bench/certified_misses.py --config configs/med-mpd-p5.yaml \
        --targets bench/results/robust-60/p5/targets.csv --base BASE_BIN --bin build/bin --out DIR

Two runs of `lungplan-plan --out` on the same targets, in one go:
  * timing: the change (--bin) with the time limit (default 10 s), --first-only and 2 threads: the
    planning time of every miss certified out of reach (details.certificate) and of the others;
  * replay: the baseline (--base, a build before the certificate) and the change with one thread and
    an iteration limit (default 30 000, past the sweep's 20 000), where a run replays exactly: every
    plan file is compared with the baseline's, with its provenance and timings left out. Only the
    certified misses may differ (their reason and details); any other difference fails (exit 1).
Writes DIR/summary.md and DIR/targets.csv (one row per target: status, certified, planning times).
"""

import argparse
import csv
import json
import statistics
import subprocess
import sys
from pathlib import Path

TIMING_KEYS = ("planning_time_s", "time_to_first_plan_s", "provenance", "history")
VOLATILE_DETAILS = ("history",)  # the costs' times


def plan(binary, config, targets, out, *args):
    cmd = [str(Path(binary) / "lungplan-plan"), "--config", str(config), "--targets", str(targets), "--out", str(out),
           *args]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode not in (0, 4):
        sys.exit(f"certified_misses.py: {' '.join(cmd)} exited {r.returncode}:\n{r.stderr[-2000:]}")


def load(folder):
    out = {}
    for f in sorted(Path(folder).glob("*.json")):
        if f.name == "manifest.json":
            continue
        out[f.stem] = json.loads(f.read_text())
    return out


def comparable(p):
    q = {k: v for k, v in p.items() if k not in TIMING_KEYS}
    q["details"] = {k: v for k, v in p.get("details", {}).items() if k not in VOLATILE_DETAILS}
    if "margin" in q["details"]:
        q["details"]["margin"] = {k: v for k, v in q["details"]["margin"].items() if k != "time_s"}
    q["history_costs"] = [h["cost"] if isinstance(h, dict) else h[1] for h in p.get("history", [])]
    if "counters" in q["details"]:
        q["details"]["counters"] = {k: v for k, v in q["details"]["counters"].items() if not k.endswith("_ms")}
    return q


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", required=True)
    ap.add_argument("--targets", required=True)
    ap.add_argument("--base", required=True, help="lungplan executables before the certificate")
    ap.add_argument("--bin", default="build/bin")
    ap.add_argument("--out", required=True)
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--iterations", type=int, default=30000)
    ap.add_argument("--report-only", action="store_true", help="compare the plan files already in --out")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    timed = out / "timed"
    if not a.report_only:
        plan(a.bin, a.config, a.targets, timed, "--time-limit", str(a.time_limit), "--first-only", "--threads", "2")
        replay = ["--time-limit", "86400", "--iteration-limit", str(a.iterations), "--threads", "1"]
        plan(a.base, a.config, a.targets, out / "replay-base", *replay)
        plan(a.bin, a.config, a.targets, out / "replay-change", *replay)
    t, base, change = load(timed), load(out / "replay-base"), load(out / "replay-change")
    rows, differ = [], []
    for tid in t:
        p = t[tid]
        certified = "certificate" in p.get("details", {})
        same = comparable(base[tid]) == comparable(change[tid])
        if not same and not (certified and "certificate" in change[tid].get("details", {})):
            differ.append(tid)
        rows.append({"target": tid, "status": p["status"], "certified": int(certified),
                     "planning_time_s": p.get("planning_time_s", 0.0),
                     "replay_base_s": base[tid].get("planning_time_s", 0.0),
                     "replay_change_s": change[tid].get("planning_time_s", 0.0), "replay_same": int(same)})
    with open(out / "targets.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    cert = [r for r in rows if r["certified"]]
    other_miss = [r for r in rows if not r["certified"] and r["status"] != "found"]
    found = [r for r in rows if r["status"] == "found"]
    lines = [f"# Certified misses: {a.config}, {len(rows)} targets", "",
             f"timing run ({a.time_limit:g} s, first plan, 2 threads): {len(found)} found, {len(cert)} certified out "
             f"of reach, {len(other_miss)} other misses",
             ""]
    if cert:
        times = [r["planning_time_s"] for r in cert]
        lines.append(f"certified misses: planning time median {statistics.median(times):.3f} s, max {max(times):.3f} s "
                     f"(within 0.5 s: {sum(x <= 0.5 for x in times)} of {len(times)})")
        lines.append(f"  the same targets replayed (one thread, {a.iterations} iterations): baseline median "
                     f"{statistics.median(r['replay_base_s'] for r in cert):.3f} s, change median "
                     f"{statistics.median(r['replay_change_s'] for r in cert):.3f} s")
    if other_miss:
        lines.append(f"other misses: planning time median {statistics.median(r['planning_time_s'] for r in other_miss):.3f} s")
    lines += ["", f"replay: {sum(r['replay_same'] for r in rows)} of {len(rows)} plan files identical to the baseline's "
              f"(provenance and timings aside); differing beyond the certified misses: {differ or 'none'}"]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
