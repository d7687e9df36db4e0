"""A `lungplan serve` of its own for a test: a copy of a prepared workspace, the server started on a
free port, its ready line read, and stopped (SIGTERM, exit 143) at the end.

    with Served(bin_dir, small_workspace, work_dir) as s:
        s.get("/api/workspace"); s.post("/api/plan", {...})

The token printed in the ready line is `s.token`; `s.url` is the address without it and `s.page_url`
with it (what a user opens). Requests carry it as `Authorization: Bearer` unless told otherwise, and
POSTs say their body is JSON.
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


READY = re.compile(r"lungplan serve: listening on (https?://[0-9.]+:\d+/)(?:\?token=([0-9A-Za-z._~-]+))?$")


class Served:
    def __init__(self, bin_dir, workspace, work, config_text=None, args=(), ready_timeout=None):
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
        m = READY.match(line)
        if not m:
            self.proc.kill()
            raise RuntimeError(f"no ready line from lungplan serve: {line!r}; log {self.work / 'serve.log'}")
        self.url, self.token = m.group(1), m.group(2) or ""
        self.page_url = self.url + (f"?token={self.token}" if self.token else "")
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

    def request(self, method, path, body=None, timeout=120, headers=None, token=True):
        """(status, body bytes, headers) of one request; a 4xx or 5xx is an answer, not an exception.
        `headers` are added (a value None leaves that header out); token=False sends no token."""
        data = body if isinstance(body, (bytes, type(None))) else json.dumps(body).encode()
        send = {}
        if token and self.token:
            send["Authorization"] = f"Bearer {self.token}"
        if method == "POST":
            send["Content-Type"] = "application/json"
        send.update(headers or {})
        req = urllib.request.Request(self.url.rstrip("/") + path, data=data, method=method,
                                     headers={k: v for k, v in send.items() if v is not None})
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
