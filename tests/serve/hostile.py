#!/usr/bin/python3
"""Hostile clients against a running `lungplan serve` (a copy of the small phantom's workspace).

    /usr/bin/python3 tests/serve/hostile.py --bin build/bin --workspace SMALL_WS --work DIR [--count 1000]

--count malformed or oversized requests (bodies that are not JSON, wrong types, NaN and infinities,
targets outside the volume, unknown keys and paths, a 10 MB body, slices out of range, bad query
parameters, raw bytes that are not HTTP), then 20 clients at once mixing plans, streams they drop
half way, slices and meshes. Every answer must be 200 or 4xx (4xx carrying {"error": ...}), the
server must still plan correctly after, and its peak memory (VmHWM) stay bounded. Prints the
figures; exits 1 on any failure.
"""

import argparse
import json
import os
import random
import socket
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Served  # noqa: E402

FAILURES = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what)
    if not ok:
        FAILURES.append(what)


def peak_kb(pid):
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return 0


def cpu_s(pid):
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def malformed(rng, nodule):
    """One hostile request: (method, path, body)."""
    kind = rng.randrange(16)
    if kind == 0:
        return "POST", "/api/plan", bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
    if kind == 1:
        return "POST", "/api/plan", b'{"target": [1, 2'
    if kind == 2:
        return "POST", "/api/plan", b'{"target": [NaN, 0, 0]}'
    if kind == 3:
        return "POST", "/api/plan", json.dumps({"target": ["a", 0, 0]}).encode()
    if kind == 4:
        return "POST", "/api/plan", json.dumps({"target": [1e308, -1e308, 0]}).encode()
    if kind == 5:
        return "POST", "/api/plan", json.dumps({"target": nodule, "frame": "XYZ"}).encode()
    if kind == 6:
        return "POST", "/api/plan", json.dumps({"target": nodule, "time_limit": -1}).encode()
    if kind == 7:
        extra = rng.choice([{"bogus": 1}, {"robot": "nope"}, {"robot": 5}, {"robot": "../default"}])
        return "POST", "/api/plan", json.dumps({"target": nodule, **extra}).encode()
    if kind == 8:
        return "POST", "/api/plan", json.dumps({"target": nodule, "id": "../../etc/passwd"}).encode()
    if kind == 9:
        return "GET", f"/api/slice/axial/{rng.choice([-1, 10**6, 10**12])}", None
    if kind == 10:
        return "GET", "/api/slice/oblique/3", None
    if kind == 11:
        return "GET", "/api/slice/axial/3?window=-5", None
    if kind == 12:
        return "GET", rng.choice(["/nothing", "/api/../../etc/passwd", "/api/mesh/bones", "/api/volume/ct", "/api/plan/nope"]), None
    if kind == 13:
        return "GET", "/api/plan/stream?target=1,2", None
    if kind == 14:
        return "POST", "/api/save", b'{"ids": "all"}'
    return "POST", "/api/plan", json.dumps({"target": nodule, "seed": 1.5}).encode()


def raw(url, data, timeout=10):
    host, port = url.split("//")[1].rstrip("/").split(":")
    with socket.create_connection((host, int(port)), timeout=timeout) as s:
        s.sendall(data)
        try:
            return s.recv(4096)
        except socket.timeout:
            return b""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--count", type=int, default=1000)
    a = ap.parse_args()
    # Under a sanitizer (scripts/tsan) fewer requests, and no bound on its memory.
    sanitized = bool(os.environ.get("LUNGPLAN_SANITIZED"))
    if sanitized:
        a.count = min(a.count, 200)
    rng = random.Random(7)
    # One planner thread, so that a seed replays a plan exactly (checked at the end).
    config = "workspace: ws\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 2\n"
    with Served(a.bin, a.workspace, a.work, config_text=config) as s:
        ws = s.get("/api/workspace")
        nodule = ws["nodules"][0]["lps"]
        good = s.post("/api/plan", {"target": nodule, "time_limit": 1, "seed": 1, "first_only": True})
        before = peak_kb(s.proc.pid)
        statuses, bad_bodies = {}, 0
        t0 = time.time()
        for i in range(a.count):
            if i % 100 == 99:  # raw bytes that are not HTTP, and a header line 64 kB long
                answer = raw(s.url, bytes(rng.randrange(256) for _ in range(300)) if i % 200 == 99 else
                             b"GET / HTTP/1.1\r\nX-Long: " + b"a" * 65536 + b"\r\n\r\n")
                statuses["raw"] = statuses.get("raw", 0) + 1
                continue
            method, path, body = malformed(rng, nodule)
            status, data, _ = s.request(method, path, body, timeout=60)
            statuses[status] = statuses.get(status, 0) + 1
            if 400 <= status < 500:
                try:
                    if "error" not in json.loads(data):
                        bad_bodies += 1
                except json.JSONDecodeError:
                    bad_bodies += 1
        big = s.request("POST", "/api/plan", b"{" + b" " * (10 << 20) + b"}")[0]
        took = time.time() - t0
        print(f"{a.count} hostile requests in {took:.1f} s: answers {statuses}; a 10 MB body: {big}")
        check(all(k == "raw" or k == 200 or 400 <= k < 500 for k in statuses), "every answer is 200 or 4xx")
        check(bad_bodies == 0, f"every 4xx names its fault in {{\"error\": ...}} ({bad_bodies} do not)")
        check(big == 413, f"a 10 MB body is refused with 413 ({big})")
        check(s.proc.poll() is None, "the server is still running")

        # 20 clients at once: plans (some dropped half way through their stream), slices, meshes.
        answers, lock = [], threading.Lock()

        def client(k):
            r = random.Random(k)
            for _ in range(6):
                what = r.randrange(4)
                if what == 0:
                    st = s.request("POST", "/api/plan", {"target": nodule, "time_limit": 0.3})[0]
                elif what == 1:
                    st = s.request("GET", f"/api/slice/{r.choice(['axial', 'coronal', 'sagittal'])}/{r.randrange(40)}")[0]
                elif what == 2:
                    st = s.request("GET", "/api/mesh/airways")[0]
                else:  # a stream dropped after its first bytes
                    host, port = s.url.split("//")[1].rstrip("/").split(":")
                    with socket.create_connection((host, int(port)), timeout=30) as c:
                        q = ",".join(str(x) for x in nodule)
                        c.sendall(f"GET /api/plan/stream?target={q}&time_limit=5 HTTP/1.1\r\nHost: {host}:{port}\r\n"
                                  f"Authorization: Bearer {s.token}\r\n\r\n".encode())
                        head = c.recv(256)
                        st = int(head.split()[1]) if head.startswith(b"HTTP/1.1") else 0
                with lock:
                    answers.append(st)

        t1 = time.time()
        threads = [threading.Thread(target=client, args=(k,)) for k in range(20)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        print(f"20 clients, {len(answers)} requests in {time.time() - t1:.1f} s: answers "
              f"{ {x: answers.count(x) for x in set(answers)} }")
        check(all(x == 200 for x in answers), "every concurrent client's request is answered 200")
        # A stream dropped half way (its time limit 5 s) stops planning at its next beat: a second
        # after the clients are done, the server spends (almost) no CPU.
        time.sleep(1.0)
        c0 = cpu_s(s.proc.pid)
        time.sleep(1.5)
        idle = cpu_s(s.proc.pid) - c0
        check(idle < 0.3, f"the dropped streams' planning has ended ({idle:.2f} s of CPU in the next 1.5 s)")
        # The dropped streams' planning ends at their next beat: the server is idle again soon.
        again = s.post("/api/plan", {"target": nodule, "time_limit": 1, "seed": 1, "first_only": True})
        check(again["status"] == "found" and again["stages"] == good["stages"],
              "after all that, the same request gets the same plan (seed 1, first plan)")
        after = peak_kb(s.proc.pid)
        print(f"peak memory (VmHWM): {before / 1024:.0f} MB before the hostile clients, {after / 1024:.0f} MB after")
        if not sanitized:
            check(after < before + 400 * 1024, "peak memory grows by less than 400 MB")
        check(s.stop() == 143, "SIGTERM still ends it with 143")
    print(f"{len(FAILURES)} failed")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
