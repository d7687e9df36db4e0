"""Headless Chromium driven over the DevTools protocol (--remote-debugging-pipe): load a page,
collect its console errors and uncaught exceptions, wait until it says it is ready, click, screenshot.

    from chromium import load, Browser
    errors, png, ready = load("page.html")
    with Browser() as b:
        b.navigate(url); b.wait_for("window.ready === true"); b.mouse("mousePressed", x, y); b.screenshot()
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


class Browser:
    """A headless Chromium with one page, for a `with` block: navigate, evaluate, wait, click, shoot."""

    def __init__(self, width=1280, height=800, chromium="chromium", args=()):
        self.width, self.height, self.chromium, self.args = width, height, chromium, list(args)

    def __enter__(self):
        self.profile = tempfile.TemporaryDirectory()
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()

        # The browser reads commands from fd 3 and writes answers to fd 4.
        def fds():
            os.dup2(to_r, 3)
            os.dup2(from_w, 4)

        self.proc = subprocess.Popen(
            [self.chromium, "--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
             "--enable-unsafe-swiftshader", "--remote-debugging-pipe", f"--user-data-dir={self.profile.name}",
             f"--window-size={self.width},{self.height}", "--hide-scrollbars", *self.args, "about:blank"],
            preexec_fn=fds, pass_fds=(3, 4), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_r)
        os.close(from_w)
        self.fds = (to_w, from_r)
        self.pipe = Pipe(self.proc, to_w, from_r)
        try:
            target = self.pipe.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            self.session = self.pipe.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Runtime.enable", "Log.enable", "Page.enable"):
                self.call(domain)
            self.call("Emulation.setDeviceMetricsOverride",
                      {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False})
        except Exception:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc):
        try:
            self.pipe.send("Browser.close")
            self.proc.wait(timeout=10)
        except Exception:  # noqa: BLE001 (whatever happened, the browser goes)
            self.proc.kill()
        for fd in self.fds:
            os.close(fd)
        self.profile.cleanup()

    def call(self, method, params=None, timeout=60):
        return self.pipe.call(method, params, session=self.session, timeout=timeout)

    def navigate(self, url):
        self.call("Page.navigate", {"url": url})

    def evaluate(self, expr):
        r = self.call("Runtime.evaluate", {"expression": expr, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expr}: {r['exceptionDetails'].get('text')}")
        return r.get("result", {}).get("value")

    def wait_for(self, expr, timeout=60):
        """Whether `expr` became true within `timeout` seconds."""
        end = time.time() + timeout
        while time.time() < end:
            if self.evaluate(expr) is True:
                return True
            time.sleep(0.2)
        return False

    def mouse(self, kind, x, y):
        """kind: mousePressed, mouseMoved or mouseReleased, with the left button, at page pixel (x, y)."""
        self.call("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y, "button": "left",
                                               "buttons": 0 if kind == "mouseReleased" else 1, "clickCount": 1})

    def screenshot(self):
        return base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"])

    def errors(self):
        while (msg := self.pipe.read(0.2)) is not None:
            self.pipe.events.append(msg)
        return console_errors(self.pipe.events)


def load(page, width=1280, height=800, ready_expr="window.lungplanReady === true", timeout=90, chromium="chromium"):
    """Loads `page` (a path); returns (errors, PNG bytes, whether ready_expr became true)."""
    with Browser(width, height, chromium) as b:
        b.navigate(Path(page).resolve().as_uri())
        ready = b.wait_for(ready_expr, timeout)
        png = b.screenshot()
        return b.errors(), png, ready
