#!/usr/bin/python3
"""lungplan serve's latency: random targets posted one after another, request to verified first plan.

    /usr/bin/python3 bench/serve_latency.py --config configs/med-mpd-p5.yaml \
        --targets bench/results/robust-60/p5/targets.csv --count 50 --bin build/bin --out DIR

Starts `lungplan serve CONFIG --threads 1 --port 0` on the config's workspace (prepared through
reach), waits for its ready line, then posts the first --count targets one at a time
(`{"target", "first_only": true, "seed": 1}`) and times each request from send to answer (the
plan found and verified, or the miss). Then plans the same targets with
`lungplan-plan --first-only --threads 1 --seed 1 --out` and compares every plan file with the
server's, leaving out what is about time (provenance, planning times, the history's times, the
margin's time, counters in milliseconds) and the id: a plan found or a miss certified must be
identical; a miss that spent the whole time limit only of the same status (a time-bounded search
does not replay). Writes DIR/latency.csv, DIR/served/ (the server's plans) and DIR/summary.md;
exits 1 on a difference.
"""

import argparse
import csv
import json
import re
import signal
import statistics
import subprocess
import sys
import time
import urllib.request
from pathlib import Path


def comparable(p):
    q = {k: v for k, v in p.items() if k not in ("provenance", "planning_time_s", "time_to_first_plan_s", "id", "history")}
    d = dict(q.get("details", {}))
    if "margin" in d:
        d["margin"] = {k: v for k, v in d["margin"].items() if k != "time_s"}
    if "counters" in d:
        d["counters"] = {k: v for k, v in d["counters"].items() if not k.endswith("_ms")}
    d["reason"] = re.sub(r"target \S+ ", "target ", d.get("reason", "")) if "reason" in d else None
    q["details"] = d
    q["history"] = [h["cost"] if isinstance(h, dict) else h[1] for h in p.get("history", [])]
    return q


def percentile(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, int(round(q * (len(xs) - 1)))))]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", required=True)
    ap.add_argument("--targets", required=True)
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--bin", default="build/bin")
    ap.add_argument("--out", required=True)
    ap.add_argument("--time-limit", type=float, default=10.0)
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    targets = list(csv.DictReader(open(a.targets)))[: a.count]
    log = open(out / "serve.log", "w")
    t_start = time.time()
    proc = subprocess.Popen([str(Path(a.bin) / "lungplan"), "serve", a.config, "--threads", "1", "--port", "0", "-q"],
                            stdout=subprocess.PIPE, stderr=log, text=True)
    line = proc.stdout.readline()
    m = re.match(r"lungplan serve: listening on (http://[0-9.]+:\d+/)\?token=(\w+)", line)
    if not m:
        proc.kill()
        sys.exit(f"serve_latency.py: no ready line ({line!r}); see {out / 'serve.log'}")
    startup = time.time() - t_start
    url, token = m.group(1).rstrip("/"), m.group(2)
    rows, served = [], {}
    try:
        for t in targets:
            body = json.dumps({"target": [float(t["x"]), float(t["y"]), float(t["z"])], "first_only": True, "seed": 1,
                               "time_limit": a.time_limit, "id": t["id"]}).encode()
            req = urllib.request.Request(url + "/api/plan", data=body, method="POST",
                                         headers={"Authorization": f"Bearer {token}", "Content-Type": "application/json"})
            t0 = time.perf_counter()
            with urllib.request.urlopen(req, timeout=600) as r:
                plan = json.loads(r.read())
            took = time.perf_counter() - t0
            served[t["id"]] = plan
            rows.append({"target": t["id"], "status": plan["status"], "request_s": took,
                         "planning_time_s": plan.get("planning_time_s", 0.0),
                         "certified": int("certificate" in plan.get("details", {}))})
    finally:
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=60)
        log.close()
    # The same targets through lungplan-plan, one thread, seed 1, first plan.
    csv_path = out / "targets.csv"
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["id", "x", "y", "z"])
        w.writeheader()
        for t in targets:
            w.writerow({k: t[k] for k in ("id", "x", "y", "z")})
    r = subprocess.run([str(Path(a.bin) / "lungplan-plan"), "--config", a.config, "--targets", str(csv_path),
                        "--first-only", "--threads", "1", "--seed", "1", "--time-limit", str(a.time_limit),
                        "--out", str(out / "tool")], capture_output=True, text=True)
    if r.returncode not in (0, 4):
        sys.exit(f"serve_latency.py: lungplan-plan exited {r.returncode}: {r.stderr[-1500:]}")
    (out / "served").mkdir(exist_ok=True)
    for tid, plan in served.items():
        (out / "served" / f"{tid}.json").write_text(json.dumps(plan))
    # A plan found, and a miss certified, replay exactly; a miss that spent the whole time limit
    # does not (how far a search gets in 10 s varies): its counters and its reason's counts differ.
    differ, timed_out = [], []
    for row in rows:
        tool = json.loads((out / "tool" / f"{row['target']}.json").read_text())
        row["same_as_tool"] = int(comparable(tool) == comparable(served[row["target"]]))
        if row["same_as_tool"]:
            continue
        if row["status"] != "found" and not row["certified"] and tool["status"] == row["status"]:
            timed_out.append(row["target"])
        else:
            differ.append(row["target"])
    with open(out / "latency.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    found = [x for x in rows if x["status"] == "found"]
    lines = [f"# lungplan serve latency: {a.config}, {len(rows)} targets posted one after another", "",
             f"start-up to the ready line: {startup:.1f} s; the server's exit on SIGTERM: {code}", ""]
    for name, xs in (("all requests", rows), ("found", found),
                     ("misses", [x for x in rows if x["status"] != "found"])):
        if not xs:
            continue
        t = [x["request_s"] * 1000 for x in xs]
        lines.append(f"{name} ({len(xs)}): request to answer p50 {percentile(t, 0.5):.1f} ms, p95 "
                     f"{percentile(t, 0.95):.1f} ms, max {max(t):.1f} ms")
    cert = [x for x in rows if x["certified"]]
    if cert:
        lines.append(f"certified out of reach ({len(cert)}): answered in at most {max(x['request_s'] for x in cert):.3f} s")
    lines += ["", f"plans identical in content to lungplan-plan --first-only --threads 1 --seed 1: "
              f"{sum(x['same_as_tool'] for x in rows)} of {len(rows)}; misses that spent the time limit, the same "
              f"status but not the same counts: {timed_out or 'none'}; any other difference: {differ or 'none'}"]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
