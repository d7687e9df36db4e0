"""Headless Chromium driven over the DevTools protocol (--remote-debugging-pipe): load a page,
collect its console errors and uncaught exceptions, wait until it says it is ready, screenshot it.

    from chromium import load
    errors, png, ready = load("page.html")
"""

import base64
import json
import os
import select
import subprocess
import tempfile
import time
from pathlib import Path


class Pipe:
    def __init__(self, proc, to_browser, from_browser):
        self.proc, self.out, self.inp = proc, to_browser, from_browser
        self.next_id, self.buf, self.events = 0, b"", []

    def send(self, method, params=None, session=None):
        self.next_id += 1
        msg = {"id": self.next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self.out, json.dumps(msg).encode() + b"\0")
        return self.next_id

    def read(self, timeout):
        """The next message, or None after `timeout` seconds."""
        end = time.time() + timeout
        while b"\0" not in self.buf:
            left = end - time.time()
            if left <= 0 or not select.select([self.inp], [], [], left)[0]:
                return None
            chunk = os.read(self.inp, 1 << 20)
            if not chunk:
                raise RuntimeError("chromium closed its DevTools pipe")
            self.buf += chunk
        msg, self.buf = self.buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method, params=None, session=None, timeout=60):
        want = self.send(method, params, session)
        end = time.time() + timeout
        while time.time() < end:
            msg = self.read(end - time.time())
            if msg is None:
                break
            if msg.get("id") == want:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)
        raise TimeoutError(f"chromium did not answer {method}")


def console_errors(events):
    out = []
    for e in events:
        m, p = e.get("method"), e.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append("console.error: " + " ".join(str(a.get("value", a.get("description", ""))) for a in p["args"]))
        elif m == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            out.append("uncaught: " + d.get("exception", {}).get("description", d.get("text", "")))
        elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
            out.append(f"log {p['entry'].get('source')}: {p['entry'].get('text')}")
    return out


def load(page, width=1280, height=800, ready_expr="window.lungplanReady === true", timeout=90, chromium="chromium"):
    """Loads `page` (a path); returns (errors, PNG bytes, whether ready_expr became true)."""
    with tempfile.TemporaryDirectory() as profile:
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        # The browser reads commands from fd 3 and writes answers to fd 4.
        def fds():
            os.dup2(to_r, 3)
            os.dup2(from_w, 4)

        proc = subprocess.Popen(
            [chromium, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--remote-debugging-pipe", f"--user-data-dir={profile}",
             f"--window-size={width},{height}", "--hide-scrollbars", "about:blank"],
            preexec_fn=fds, pass_fds=(3, 4), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_r)
        os.close(from_w)
        pipe = Pipe(proc, to_w, from_r)
        try:
            target = pipe.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            session = pipe.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Runtime.enable", "Log.enable", "Page.enable"):
                pipe.call(domain, session=session)
            pipe.call("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}, session=session)
            pipe.call("Page.navigate", {"url": Path(page).resolve().as_uri()}, session=session)
            ready, end = False, time.time() + timeout
            while time.time() < end:
                r = pipe.call("Runtime.evaluate", {"expression": ready_expr, "returnByValue": True}, session=session)
                if r.get("result", {}).get("value") is True:
                    ready = True
                    break
                time.sleep(0.25)
            shot = pipe.call("Page.captureScreenshot", {"format": "png"}, session=session)
            while (msg := pipe.read(0.2)) is not None:
                pipe.events.append(msg)
            return console_errors(pipe.events), base64.b64decode(shot["data"]), ready
        finally:
            try:
                pipe.send("Browser.close")
                proc.wait(timeout=10)
            except Exception:  # noqa: BLE001 (whatever happened, the browser goes)
                proc.kill()
            os.close(to_w)
            os.close(from_r)
