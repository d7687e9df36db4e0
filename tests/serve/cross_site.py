#!/usr/bin/python3
"""Web pages of other sites against a running `lungplan serve`, in headless Chromium (the browser's
own CORS, cookies and Fetch Metadata, not a client of ours).

    /usr/bin/python3 tests/serve/cross_site.py --bin build/bin --workspace SMALL_WS --work DIR

The browser first opens the station with its token (so it holds the station's cookie, as a
clinician's browser would) and a plan is made. Then it visits pages served from another port of
this machine, as http://localhost:P (another site) and as http://127.0.0.1:P (the same site as the
station, so the SameSite cookie goes along): each tries fetch() POSTs to /api/save and /api/plan
(no-cors as text/plain, and CORS as JSON), a read of /api/volume/lungs, and a form POST to
/api/save. Last, DNS rebinding: a page of http://evil.example:STATION (evil.example reaches the
station through a proxy of the test's, as a rebound name reaches it) reads /api/volume/lungs and
posts to /api/save, all of it the page's own origin to the browser. Nothing may be saved or planned, no page may read an answer, and the station's
log names each refusal. Exits 1 on any failure.
"""

import argparse
import http.client
import http.server
import json
import re
import sys
import threading
import urllib.parse
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "review"))
from chromium import Browser  # noqa: E402
from common import Served  # noqa: E402

FAILURES = []

ATTACK = """<!doctype html><html><body><iframe name="sink"></iframe><script>
const S = "__STATION__";
const results = (window.results = {});
async function attempt(name, f) {
  try {
    const r = await f();
    results[name] = r.type === "opaque" ? "opaque" : "read " + r.status + " " + (await r.text()).slice(0, 80);
  } catch (e) {
    results[name] = "blocked";
  }
}
(async () => {
  await attempt("save_no_cors", () => fetch(S + "/api/save", {method: "POST", mode: "no-cors", credentials: "include",
                                                          headers: {"Content-Type": "text/plain"}, body: "{}"}));
  await attempt("plan_no_cors", () => fetch(S + "/api/plan", {method: "POST", mode: "no-cors", credentials: "include",
                                                          body: JSON.stringify({target: __TARGET__})}));
  await attempt("save_json", () => fetch(S + "/api/save", {method: "POST", credentials: "include",
                                                       headers: {"Content-Type": "application/json"}, body: "{}"}));
  await attempt("read_volume", () => fetch(S + "/api/volume/lungs", {credentials: "include"}));
  const f = document.createElement("form");
  f.method = "POST"; f.action = S + "/api/save"; f.enctype = "text/plain"; f.target = "sink";
  const i = document.createElement("input");
  i.name = '{"ids": [], "x": "'; i.value = '"}';
  f.appendChild(i); document.body.appendChild(f);
  document.querySelector("iframe").addEventListener("load", () => { results.form = "sent"; window.done = true; });
  f.submit();
  setTimeout(() => { window.done = true; }, 5000);
})();
</script></body></html>"""


def check(ok, what, detail=""):
    print(("ok   " if ok else "FAIL ") + what + ("" if ok or not detail else f": {detail}"), flush=True)
    if not ok:
        FAILURES.append(what)


class Pages(http.server.ThreadingHTTPServer):
    """The other site: /attack.html aimed at the station. It is also the browser's proxy for
    evil.example alone (Chromium goes direct to loopback): there it serves the page as
    http://evil.example:STATION/attack.html and forwards every other request to the station
    unchanged, Host and cookies and all, which is what a rebound DNS name does."""

    def __init__(self, station_port, target):
        self.station_port, self.target = station_port, target
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(h):  # noqa: N802
                h.route()

            def do_POST(h):  # noqa: N802
                h.route()

            def route(h):
                if not h.path.startswith("http://"):
                    return h.page(f"http://127.0.0.1:{outer.station_port}")
                u = urllib.parse.urlsplit(h.path)
                if u.path == "/attack.html":
                    return h.page(f"http://{u.netloc}")
                h.forward(u.path + (f"?{u.query}" if u.query else ""))

            def page(h, station):
                body = ATTACK.replace("__STATION__", station).replace("__TARGET__", json.dumps(outer.target)).encode()
                h.send_response(200)
                h.send_header("Content-Type", "text/html")
                h.send_header("Content-Length", str(len(body)))
                h.end_headers()
                h.wfile.write(body)

            def forward(h, path):
                body = h.rfile.read(int(h.headers.get("Content-Length") or 0))
                headers = {k: v for k, v in h.headers.items()
                           if k.lower() not in ("proxy-connection", "connection", "keep-alive")}
                c = http.client.HTTPConnection("127.0.0.1", outer.station_port, timeout=30)
                c.request(h.command, path, body or None, headers)
                r = c.getresponse()
                data = r.read()
                h.send_response(r.status)
                for k, v in r.getheaders():
                    if k.lower() not in ("transfer-encoding", "connection", "content-length"):
                        h.send_header(k, v)
                h.send_header("Content-Length", str(len(data)))
                h.end_headers()
                h.wfile.write(data)

            def log_message(h, *args):
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()


def plan_stage(ws):
    d = Path(ws) / "plans"
    return {p.name: p.read_bytes() for p in sorted(d.glob("*"))} if d.is_dir() else {}


def visit(b, url, name):
    b.navigate(url)
    ok = b.wait_for("window.done === true", 30)
    results = b.evaluate("JSON.stringify(window.results || {})")
    results = json.loads(results) if results else {}
    check(ok, f"{name}: the page made its attempts", str(results))
    read = {k: v for k, v in results.items() if v.startswith("read 2")}
    check(not read, f"{name}: no answer of the station was read", str(read))
    return results


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--work", required=True)
    a = ap.parse_args()
    config = "workspace: ws\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 1\n"
    with Served(a.bin, a.workspace, a.work, config_text=config) as s:
        port = int(s.url.rstrip("/").rsplit(":", 1)[1])
        nodule = s.get("/api/workspace")["nodules"][0]["lps"]
        s.post("/api/plan", {"target": nodule, "first_only": True})
        before = plan_stage(s.ws)
        pages = Pages(port, nodule)
        other = pages.server_address[1]
        with Browser(args=[f"--proxy-server=http://127.0.0.1:{other}"]) as b:
            b.navigate(s.page_url)
            check(b.wait_for("window.station && window.station.ready === true", 90), "the station's page opens with its token")
            check(b.evaluate("document.cookie") == "", "the page's script cannot read the token's cookie (HttpOnly)")
            visit(b, f"http://localhost:{other}/attack.html", "another site (localhost)")
            visit(b, f"http://127.0.0.1:{other}/attack.html", "another port of the same site (127.0.0.1)")
            rebind = visit(b, f"http://evil.example:{port}/attack.html", "DNS rebinding (evil.example)")
            check(rebind.get("read_volume", "").startswith("read 403"),
                  "DNS rebinding: the browser reads the station's own answer, a 403", str(rebind.get("read_volume")))
        plans = s.get("/api/plans")
        check(len(plans) == 1, "nothing was planned by the other pages", f"{len(plans)} plans")
        check(plan_stage(s.ws) == before, "nothing was saved by the other pages")
    log = (Path(a.work) / "serve.log").read_text()
    refusals = re.findall(r"refused (\w+) (\S+) from \S+: (\d+) (.*)", log)
    print(f"{len(refusals)} refusals in the station's log")
    saves = [r for r in refusals if r[1] == "/api/save" and r[0] == "POST"]
    check(any(f"Origin 'http://localhost:{other}'" in r[3] for r in saves), "the log names a save from localhost's page")
    check(any(f"Origin 'http://127.0.0.1:{other}'" in r[3] for r in saves), "the log names a save from the other port")
    check(any("Host 'evil.example'" in r[3] for r in refusals), "the log names the rebound Host")
    check(any(r[0] == "POST" and r[1] == "/api/plan" for r in refusals), "the log names the refused plans")
    print(f"{len(FAILURES)} failure(s)")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
