#!/usr/bin/python3
"""Faults while `lungplan serve` saves: SIGKILLs at random points of POST /api/save, a full disk,
and a second server on the same workspace.

    /usr/bin/python3 tests/serve/faults.py --bin build/bin --workspace SMALL_WS --work DIR [--kills 200]

- Kills: one workspace, saved into again and again. Each round starts a server on it, plans the
  phantom's nodules (a new seed each round), sends POST /api/save and SIGKILLs the server after a
  random delay of up to twice a save's time. The plan stage must then be wholly what it was before
  (every file's bytes) or wholly the new save (its manifest lists exactly the files there, the ids
  saved, and `lungplan status` reads every one of them fresh), never a mix; what a killed save left
  beside it is gone once the next server has started. The rounds killed mid-save (their leftover
  seen) are counted, and must be some.
- A full disk (a tmpfs just large enough, then filled): the save answers 507 naming the cause,
  the plan stage is as it was and no temporary file is left; with room again the same save is 200.
- A second server on a workspace a server holds: exit 2, naming the holder.
- SIGTERM at once after the ready line, again and again: every server ends with 143.
Under a sanitizer (LUNGPLAN_SANITIZED) 40 kills. Exits 1 on any failure.
"""

import argparse
import json
import os
import random
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import READY, Served  # noqa: E402

FAILURES = []
CONFIG = "workspace: ws\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 1\n"


def check(ok, what, detail=""):
    print(("ok   " if ok else "FAIL ") + what + ("" if ok or not detail else f": {detail}"), flush=True)
    if not ok:
        FAILURES.append(what)


def snapshot(folder):
    return {p.name: p.read_bytes() for p in sorted(Path(folder).iterdir())} if Path(folder).is_dir() else {}


def leftovers(ws):
    return sorted(p.name for p in Path(ws).iterdir() if p.name.startswith(".tmp-commit-"))


class Server:
    """A server on an existing workspace (not a copy): started, and then killed or stopped."""

    def __init__(self, bin_dir, config, log):
        self.proc = subprocess.Popen([str(Path(bin_dir) / "lungplan"), "serve", str(config), "--port", "0", "-q"],
                                     stdout=subprocess.PIPE, stderr=log, text=True)
        line = self.proc.stdout.readline()
        m = READY.match(line)
        if not m:
            self.proc.kill()
            raise RuntimeError(f"no ready line: {line!r}")
        self.url, self.token = m.group(1), m.group(2)
        self.host, port = self.url.split("//")[1].rstrip("/").split(":")
        self.port = int(port)

    def raw(self, method, path, body=b""):
        head = (f"{method} {path} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\nAuthorization: Bearer {self.token}\r\n"
                f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\nConnection: close\r\n\r\n")
        c = socket.create_connection((self.host, self.port), timeout=60)
        c.sendall(head.encode() + body)
        return c

    def call(self, method, path, body=None):
        c = self.raw(method, path, json.dumps(body).encode() if body is not None else b"")
        data = b""
        while chunk := c.recv(65536):
            data += chunk
        c.close()
        head, _, payload = data.partition(b"\r\n\r\n")
        return int(head.split()[1]), json.loads(payload) if payload else None

    def kill(self):
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=30)


def plan_all(server, seed):
    status, ws = server.call("GET", "/api/workspace")
    ids = []
    for n in ws["nodules"]:
        status, plan = server.call("POST", "/api/plan", {"target": n["lps"], "first_only": True, "seed": seed})
        if status == 200:
            ids.append(plan["id"])
    return ids


def wholly_new(bin_dir, config, ws, ids):
    """Why the plan stage is not a complete save of `ids` (None when it is)."""
    plans = Path(ws) / "plans"
    manifest = json.loads((plans / "manifest.json").read_text()) if (plans / "manifest.json").is_file() else None
    if manifest is None:
        return "no manifest"
    listed = {Path(rel).name for rel in manifest["outputs"]}
    there = {p.name for p in plans.iterdir()} - {"manifest.json"}
    if listed != there:
        return f"the manifest lists {sorted(listed)}, the folder holds {sorted(there)}"
    if {f"{i}.json" for i in ids} | {"summary.csv"} != there:
        return f"the saved ids {ids} are not the files {sorted(there)}"
    if manifest.get("report", {}).get("source") != "lungplan serve":
        return "the manifest does not say lungplan serve"
    out = subprocess.run([str(Path(bin_dir) / "lungplan"), "status", str(config)], capture_output=True, text=True)
    lines = [ln for ln in out.stdout.splitlines() if ln.strip().startswith("plans/")]
    bad = [ln for ln in lines if ln.split()[1] != "fresh"]
    if out.returncode != 0 or len(lines) != len(there) or bad:
        return f"lungplan status: {out.returncode}, {bad or out.stdout[-400:]}"
    return None


def own_workspace(a, work, name):
    """A fresh folder WORK/NAME with a copy of the workspace, the serve config and a log open."""
    d = work / name
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    shutil.copytree(a.workspace, d / "ws", ignore=shutil.ignore_patterns(".lock"))
    config = d / "serve.yaml"
    config.write_text(CONFIG)
    return d, config, open(d / "serve.log", "w")


def kill_cases(a, work, kills):
    d, config, log = own_workspace(a, work, "kills")
    # A save's time, from three saves not killed.
    s = Server(a.bin, config, log)
    ids = plan_all(s, 1)
    took = []
    for _ in range(3):
        t0 = time.perf_counter()
        status, _ = s.call("POST", "/api/save", {})
        took.append(time.perf_counter() - t0)
        check(status == 200, "a save not killed: 200")
    s.stop()
    save_s = sorted(took)[1]
    print(f"a save takes {save_s * 1000:.1f} ms; killing within {2 * save_s * 1000:.1f} ms of sending it", flush=True)
    rng = random.Random(11)
    outcomes = {"old": 0, "new": 0, "mid-save": 0}
    for k in range(kills):
        before = snapshot(d / "ws" / "plans")
        s = Server(a.bin, config, log)
        if k > 0 and leftovers(d / "ws"):
            check(False, f"round {k}: the killed save's leftover is gone once a server started", str(leftovers(d / "ws")))
        ids = plan_all(s, 100 + k)
        c = s.raw("POST", "/api/save", b"{}")
        time.sleep(rng.uniform(0, 2 * save_s))
        s.kill()
        c.close()
        if leftovers(d / "ws"):
            outcomes["mid-save"] += 1
        after = snapshot(d / "ws" / "plans")
        if after == before:
            outcomes["old"] += 1
            continue
        why = wholly_new(a.bin, config, d / "ws", ids)
        if why:
            check(False, f"round {k}: the plan stage is neither as it was nor as saved", why)
        else:
            outcomes["new"] += 1
    log.close()
    print(f"{kills} SIGKILLs during saves: {outcomes}", flush=True)
    check(outcomes["old"] + outcomes["new"] == kills, f"every one of the {kills} kills left the plan stage old or new")
    check(outcomes["mid-save"] >= max(1, kills // 20), "some kills landed in the middle of a save",
          f"{outcomes['mid-save']} of {kills}")
    s = Server(a.bin, config, open(d / "last.log", "w"))
    check(not leftovers(d / "ws"), "after the last kill a server's start removes what the save left")
    s.stop()
    temps = [str(p) for p in (d / "ws").rglob(".tmp-*")]
    check(not temps, "no temporary file is left in the workspace", str(temps[:5]))


def fill(folder):
    """Fills the file system of `folder` to the last byte; the filler's path."""
    filler = Path(folder) / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        for size in (1 << 16, 4096, 512, 1):
            try:
                while os.write(fd, b"\0" * size) == size:
                    pass
            except OSError:
                pass
    finally:
        os.close(fd)
    return filler


def full_disk_case(a, work):
    if os.geteuid() != 0:
        print("skip full disk: it needs root (mount)", flush=True)
        return
    d = work / "disk"
    shutil.rmtree(d, ignore_errors=True)
    mnt = d / "small"
    mnt.mkdir(parents=True)
    used = sum(p.stat().st_size for p in Path(a.workspace).rglob("*") if p.is_file())
    if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={used + (4 << 20)}", "tmpfs", str(mnt)]).returncode != 0:
        print("skip full disk: cannot mount a tmpfs here", flush=True)
        return
    running = []
    try:
        shutil.copytree(a.workspace, mnt / "ws", ignore=shutil.ignore_patterns(".lock"))
        config = mnt / "serve.yaml"
        config.write_text(CONFIG)
        log = open(d / "serve.log", "w")
        s = Server(a.bin, config, log)
        running.append(s)
        ids = plan_all(s, 1)
        check(s.call("POST", "/api/save", {})[0] == 200, "full disk: a first save with room")
        before = snapshot(mnt / "ws" / "plans")
        filler = fill(mnt)
        status, body = s.call("POST", "/api/save", {"ids": ids})
        check(status == 507, "full disk: the save answers 507", f"got {status}: {body}")
        check("no space" in (body or {}).get("error", ""), "full disk: the answer names the cause", str(body))
        check(snapshot(mnt / "ws" / "plans") == before, "full disk: the plan stage is as it was")
        temps = [str(p.relative_to(mnt)) for p in (mnt / "ws").rglob("*") if p.name.startswith(".tmp-")]
        check(not temps, "full disk: no temporary file or folder is left", str(temps[:5]))
        filler.unlink()
        status, body = s.call("POST", "/api/save", {"ids": ids})
        check(status == 200 and body["saved"] == len(ids), "full disk: with room again the same save is 200")
        check(s.stop() == 143, "full disk: the server still ends with 143")
        log.close()
    finally:
        for s in running:
            if s.proc.poll() is None:
                s.kill()
        subprocess.run(["umount", str(mnt)])


def second_server_case(a, work):
    with Served(a.bin, a.workspace, work / "two", config_text=CONFIG) as s:
        second = subprocess.run([str(Path(a.bin) / "lungplan"), "serve", str(s.config), "--port", "0", "-q"],
                                capture_output=True, text=True, timeout=120)
        check(second.returncode == 2, "a second server on the workspace: exit 2", f"exit {second.returncode}")
        check("in use by" in second.stderr and f"pid {s.proc.pid}" in second.stderr,
              "it names the server holding the workspace", second.stderr[-300:])


def prompt_stop_case(a, work, rounds):
    """SIGTERM at once after the ready line: every server ends with 143 (httplib's stop() before its
    listen loop has started is a no-op, and a server once ran on past such a signal)."""
    _, config, log = own_workspace(a, work, "prompt")
    codes = []
    for _ in range(rounds):
        s = Server(a.bin, config, log)
        s.proc.send_signal(signal.SIGTERM)
        try:
            codes.append(s.proc.wait(timeout=20))
        except subprocess.TimeoutExpired:
            codes.append("still running after 20 s")
            s.kill()
    log.close()
    late = [c for c in codes if c != 143]
    check(not late, f"{rounds} servers sent SIGTERM right after their ready line all end with 143", str(late))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--kills", type=int, default=200)
    a = ap.parse_args()
    if os.environ.get("LUNGPLAN_SANITIZED"):
        a.kills = min(a.kills, 40)
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    kill_cases(a, work, a.kills)
    print(f"kills: {time.time() - t0:.0f} s", flush=True)
    prompt_stop_case(a, work, 10 if os.environ.get("LUNGPLAN_SANITIZED") else 30)
    full_disk_case(a, work)
    second_server_case(a, work)
    print(f"{len(FAILURES)} failure(s)")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
