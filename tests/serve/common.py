"""A `lungplan serve` of its own for a test: a copy of a prepared workspace, the server started on a
free port, its ready line read, and stopped (SIGTERM, exit 143) at the end.

    with Served(bin_dir, small_workspace, work_dir) as s:
        s.get("/api/workspace"); s.post("/api/plan", {...})
"""

import json
import re
import shutil
import signal
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path


class Served:
    def __init__(self, bin_dir, workspace, work, config_text=None, args=()):
        self.bin, self.src, self.work = Path(bin_dir), Path(workspace), Path(work)
        self.args = list(args)
        self.config_text = config_text

    def __enter__(self):
        if self.work.exists():
            shutil.rmtree(self.work)
        self.work.mkdir(parents=True)
        self.ws = self.work / "ws"
        shutil.copytree(self.src, self.ws, ignore=shutil.ignore_patterns(".lock"))
        self.config = self.work / "serve.yaml"
        self.config.write_text(self.config_text or
                               "workspace: ws\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 2\n")
        self.log = open(self.work / "serve.log", "w")
        self.proc = subprocess.Popen([str(self.bin / "lungplan"), "serve", str(self.config), "--port", "0", "-q",
                                      *self.args], stdout=subprocess.PIPE, stderr=self.log, text=True)
        line = self.proc.stdout.readline()
        m = re.match(r"lungplan serve: listening on (http://[0-9.]+:\d+/)", line)
        if not m:
            self.proc.kill()
            raise RuntimeError(f"no ready line from lungplan serve: {line!r}; log {self.work / 'serve.log'}")
        self.url = m.group(1)
        return self

    def stop(self):
        """SIGTERM; the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.log.close()
        return self.proc.returncode

    def __exit__(self, *exc):
        self.stop()

    def request(self, method, path, body=None, timeout=120):
        """(status, body bytes, headers) of one request; a 4xx or 5xx is an answer, not an exception."""
        data = body if isinstance(body, (bytes, type(None))) else json.dumps(body).encode()
        req = urllib.request.Request(self.url.rstrip("/") + path, data=data, method=method)
        try:
            with urllib.request.urlopen(req, timeout=timeout) as r:
                return r.status, r.read(), dict(r.headers)
        except urllib.error.HTTPError as e:
            return e.code, e.read(), dict(e.headers)

    def get(self, path, timeout=120):
        status, body, _ = self.request("GET", path, timeout=timeout)
        if status != 200:
            raise RuntimeError(f"GET {path}: {status} {body[:300]!r}")
        return json.loads(body)

    def post(self, path, body, timeout=120):
        status, data, _ = self.request("POST", path, body, timeout=timeout)
        if status != 200:
            raise RuntimeError(f"POST {path}: {status} {data[:300]!r}")
        return json.loads(data)


def wait_until(predicate, timeout, step=0.2):
    end = time.time() + timeout
    while time.time() < end:
        if predicate():
            return True
        time.sleep(step)
    return False
