#!/usr/bin/python3
"""Who may drive `lungplan serve`, checked against running servers on copies of the small
phantom's workspace (docs/serve.md, "Security").

    /usr/bin/python3 tests/serve/security.py --bin build/bin --workspace SMALL_WS --work DIR

- No token: 401 on every path but the favicon, and nothing is planned or saved. A wrong token
  (one character off, shorter, longer; as a header, a query or a cookie): 401. The right one, each
  way: 200, and from the query the cookie is set (HttpOnly, SameSite=Strict).
- Host evil.example (DNS rebinding): 403, even with the token. Origin evil.example, or another
  port of this machine, on POST /api/plan and /api/save: 403. Sec-Fetch-Site cross-site or
  same-site: 403. A POST as text/plain, a form's type or with no type: 415. The station's log
  names each refusal, and the workspace's plan stage is untouched by all of it.
- --host 0.0.0.0 --no-token: exit 2 before anything is loaded. --no-token on loopback: a warning,
  and the Host and Origin checks still hold. --token-file: that token, and a short one refused.
- TLS (a self-signed certificate made here with openssl): the ready line says https, plain HTTP
  gets no answer, HTTPS with the token 200, the cookie is Secure. --host 0.0.0.0 without a
  certificate warns that the CT crosses the network in clear.
- With pydicom: the CT as a DICOM series whose headers name a patient; a server on it (it
  segments the series first) never sends the patient's name, ID, birth date or study date, in any
  answer of the API. Skipped, saying so, without pydicom.
Exits 1 on any failure.
"""

import argparse
import gzip
import http.client
import json
import os
import re
import shutil
import ssl
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Served  # noqa: E402

FAILURES = []
CONFIG = "workspace: ws\nthreads: 1\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 1\n"


def check(ok, what, detail=""):
    print(("ok   " if ok else "FAIL ") + what + ("" if ok or not detail else f": {detail}"), flush=True)
    if not ok:
        FAILURES.append(what)


def plan_stage(ws):
    """The plan stage's files and their bytes (what a refused save must not change)."""
    d = Path(ws) / "plans"
    return {p.name: p.read_bytes() for p in sorted(d.glob("*"))} if d.is_dir() else {}


def tokens_and_paths(s, nodule):
    target = ",".join(str(x) for x in nodule)
    return [("GET", "/", None), ("GET", "/station.js", None), ("GET", "/three/three.module.js", None),
            ("GET", "/api/workspace", None), ("GET", "/api/slice/axial/3", None), ("GET", "/api/mesh/airways", None),
            ("GET", "/api/volume/lungs", None), ("GET", "/api/plans", None), ("GET", "/api/plan/serve-1", None),
            ("GET", f"/api/plan/stream?target={target}&first_only=true", None),
            ("POST", "/api/plan", {"target": nodule, "first_only": True}), ("POST", "/api/save", {})]


def token_cases(s, nodule):
    paths = tokens_and_paths(s, nodule)
    before = plan_stage(s.ws)
    for method, path, body in paths:
        status = s.request(method, path, body, token=False, timeout=30)[0]
        check(status == 401, f"no token: {method} {path.split('?')[0]} answers 401", f"got {status}")
    check(s.request("GET", "/favicon.ico", token=False)[0] == 204, "no token: the favicon alone is answered")
    t = s.token
    wrong = [t[:-1] + ("0" if t[-1] != "0" else "1"), t[:-1], t + "0", "0" * len(t), ""]
    for w in wrong:
        for how, headers, path in (("header", {"Authorization": f"Bearer {w}"}, "/api/workspace"),
                                   ("query", {}, f"/api/workspace?token={w}"),
                                   ("cookie", {"Cookie": f"lungplan_token_{s.port}={w}"}, "/api/workspace")):
            status = s.request("GET", path, headers=headers, token=False)[0]
            check(status == 401, f"a wrong token ({len(w)} characters, as a {how}) answers 401", f"got {status}")
    status, _, headers = s.request("POST", "/api/plan", {"target": nodule}, token=False,
                                   headers={"Authorization": f"Bearer {wrong[0]}"})
    check(status == 401 and headers.get("WWW-Authenticate") == "Bearer", "a wrong token on POST /api/plan: 401")
    check(s.get("/api/plans") == [], "nothing was planned without the token")
    check(plan_stage(s.ws) == before, "nothing was saved without the token")
    # The right token, each way.
    check(s.request("GET", "/api/workspace")[0] == 200, "the token as Authorization: Bearer: 200")
    status, body, headers = s.request("GET", f"/?token={t}", token=False)
    cookie = headers.get("Set-Cookie", "")
    check(status == 200 and b"<html" in body.lower(), "the page opened with ?token=: 200")
    check(cookie.startswith(f"lungplan_token_{s.port}={t};") and "HttpOnly" in cookie and "SameSite=Strict" in cookie,
          "it sets the token as a cookie, HttpOnly and SameSite=Strict", cookie)
    check("Secure" not in cookie, "over plain HTTP the cookie is not marked Secure")
    check(headers.get("Referrer-Policy") == "no-referrer", "the page sends no Referer on (the token is in its address)")
    status = s.request("GET", "/api/workspace", token=False, headers={"Cookie": f"a=b; lungplan_token_{s.port}={t}"})[0]
    check(status == 200, "the token as the cookie: 200")


def site_cases(s, nodule):
    before = plan_stage(s.ws)
    made = s.post("/api/plan", {"target": nodule, "first_only": True, "time_limit": 1})
    check(made["status"] in ("found", "not_found"), "a plan with the token")
    here = s.url.rstrip("/")
    other_port = here.rsplit(":", 1)[0] + ":1"
    for host in ("evil.example", "evil.example:" + str(s.port), "127.0.0.1.evil.example"):
        for method, path, body in (("GET", "/api/volume/lungs", None), ("GET", "/api/workspace", None),
                                   ("POST", "/api/plan", {"target": nodule}), ("GET", "/", None)):
            status = s.request(method, path, body, headers={"Host": host})[0]
            check(status == 403, f"Host {host}: {method} {path} answers 403 even with the token", f"got {status}")
    for origin in ("http://evil.example", other_port, "null", here.replace("http://", "https://")):
        for path, body in (("/api/plan", {"target": nodule}), ("/api/save", {})):
            status = s.request("POST", path, body, headers={"Origin": origin})[0]
            check(status == 403, f"Origin {origin}: POST {path} answers 403", f"got {status}")
    for site in ("cross-site", "same-site"):
        for method, path, body in (("GET", "/api/volume/lungs", None), ("POST", "/api/save", {}),
                                   ("GET", "/api/plan/stream?target=" + ",".join(map(str, nodule)), None)):
            status = s.request(method, path, body, headers={"Sec-Fetch-Site": site})[0]
            check(status == 403, f"Sec-Fetch-Site {site}: {method} {path.split('?')[0]} answers 403", f"got {status}")
    status = s.request("GET", f"/?token={s.token}", token=False,
                       headers={"Sec-Fetch-Site": "cross-site", "Sec-Fetch-Mode": "navigate"})[0]
    check(status == 200, "a link from another site may open the page (with the token)", f"got {status}")
    for ctype in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x", None):
        for path in ("/api/plan", "/api/save"):
            status = s.request("POST", path, {"target": nodule} if path == "/api/plan" else {},
                               headers={"Content-Type": ctype})[0]
            check(status == 415, f"POST {path} as {ctype or 'no type'}: 415", f"got {status}")
    status = s.request("OPTIONS", "/api/save", headers={"Origin": "http://evil.example",
                                                        "Access-Control-Request-Method": "POST"})
    check(status[0] in (403, 405) and "Access-Control-Allow-Origin" not in status[2],
          "a CORS preflight is refused and allows no origin", f"got {status[0]}")
    check(plan_stage(s.ws) == before, "no refused request changed the workspace's plan stage")
    # The station's own page: same origin, JSON.
    status = s.request("POST", "/api/plan", {"target": nodule, "first_only": True, "time_limit": 1},
                       headers={"Origin": here, "Sec-Fetch-Site": "same-origin"})[0]
    check(status == 200, "the page's own origin, as JSON, with the token: 200", f"got {status}")
    status = s.request("POST", "/api/save", {"ids": [made["id"]]})[0]
    check(status == 200 and plan_stage(s.ws) != before, "and the token's save is saved", f"got {status}")


def log_names_refusals(work):
    log = (Path(work) / "serve.log").read_text()
    check(re.search(r"refused POST /api/save from 127\.0\.0\.1: 403 Origin 'http://evil\.example'", log) is not None,
          "the station's log names the refused save and its Origin")
    check("refused GET /api/volume/lungs from 127.0.0.1: 403 Host 'evil.example'" in log,
          "the log names the refused Host")
    check("refused GET /api/workspace from 127.0.0.1: 401" in log, "the log names the requests without the token")


def start(bin_dir, config, args, timeout=120):
    """A server started by hand: (exit code or None, stdout's first line, stderr so far, process)."""
    p = subprocess.Popen([str(Path(bin_dir) / "lungplan"), "serve", str(config), "--port", "0", "-q", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = p.communicate(timeout=timeout)
        return p.returncode, out, err, None
    except subprocess.TimeoutExpired:
        return None, "", "", p


def option_cases(a, work):
    cfg = work / "opts" / "serve.yaml"
    (work / "opts").mkdir(parents=True, exist_ok=True)
    shutil.copytree(a.workspace, work / "opts" / "ws", ignore=shutil.ignore_patterns(".lock"), dirs_exist_ok=True)
    cfg.write_text(CONFIG)
    t0 = time.time()
    code, _, err, _ = start(a.bin, cfg, ["--host", "0.0.0.0", "--no-token"], timeout=60)
    check(code == 2 and "--no-token" in err and "0.0.0.0" in err, "--host 0.0.0.0 --no-token: exit 2 naming both",
          f"exit {code}: {err[-300:]}")
    check(time.time() - t0 < 20, "refused before the workspace is loaded")
    short = work / "opts" / "short.token"
    short.write_text("abc\n")
    code, _, err, _ = start(a.bin, cfg, ["--token-file", str(short)], timeout=60)
    check(code == 2 and "short.token" in err and "16" in err, "a token file with a short token: exit 2 naming it",
          f"exit {code}: {err[-300:]}")
    code, _, err, _ = start(a.bin, cfg, ["--tls-cert", str(short)], timeout=60)
    check(code == 2 and "--tls-key" in err, "a certificate without its key: exit 2", f"exit {code}: {err[-300:]}")
    chosen = "a-token-chosen-by-the-user-1234"
    tf = work / "opts" / "chosen.token"
    tf.write_text(chosen + "\n")
    with Served(a.bin, a.workspace, work / "token-file", config_text=CONFIG, args=["--token-file", str(tf)]) as s:
        check(s.token == chosen, "--token-file: the ready line carries that token")
        check(s.request("GET", "/api/workspace")[0] == 200, "--token-file: that token is taken")
        check(s.request("GET", "/api/workspace", headers={"Authorization": "Bearer " + "f" * 64})[0] == 401,
              "--token-file: another is not")
    with Served(a.bin, a.workspace, work / "no-token", config_text=CONFIG, args=["--no-token"]) as s:
        check(s.token == "" and s.page_url == s.url, "--no-token: the ready line has no token")
        check(s.request("GET", "/api/workspace", token=False)[0] == 200, "--no-token: a request without one: 200")
        check(s.request("GET", "/api/volume/lungs", headers={"Host": "evil.example"})[0] == 403,
              "--no-token: the Host check still holds")
        check(s.request("POST", "/api/save", {}, headers={"Origin": "http://evil.example"})[0] == 403,
              "--no-token: the Origin check still holds")
    log = (work / "no-token" / "serve.log").read_text()
    check("warning: --no-token" in log, "--no-token prints a warning", log[-300:])


def tls_cases(a, work):
    if not shutil.which("openssl"):
        check(False, "openssl is installed (scripts/setup installs it)")
        return
    d = work / "tls-keys"
    d.mkdir(parents=True, exist_ok=True)
    cert, key = d / "cert.pem", d / "key.pem"
    made = subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj",
                           "/CN=127.0.0.1", "-keyout", str(key), "-out", str(cert)], capture_output=True)
    check(made.returncode == 0, "a self-signed certificate", made.stderr.decode()[-300:])
    with Served(a.bin, a.workspace, work / "tls", config_text=CONFIG,
                args=["--tls-cert", str(cert), "--tls-key", str(key)]) as s:
        check(s.url.startswith("https://"), "with a certificate the ready line says https", s.url)
        ctx = ssl.create_default_context(cafile=str(cert))
        ctx.check_hostname = False
        req = urllib.request.Request(s.url + f"api/workspace?token={s.token}")
        with urllib.request.urlopen(req, context=ctx, timeout=30) as r:
            check(r.status == 200, "HTTPS with the token: 200")
            check("Secure" in r.headers.get("Set-Cookie", ""), "the cookie is Secure under TLS")
        host, port = s.url.split("//")[1].rstrip("/").split(":")
        try:
            c = http.client.HTTPConnection(host, int(port), timeout=10)
            c.request("GET", f"/api/workspace?token={s.token}")
            r = c.getresponse()
            plain = r.status
        except (OSError, http.client.HTTPException):
            plain = None
        check(plain != 200, "plain HTTP on the TLS port gets no workspace", f"got {plain}")
        try:
            req = urllib.request.Request(s.url + "api/workspace")
            with urllib.request.urlopen(req, context=ctx, timeout=30) as r:
                status = r.status
        except urllib.error.HTTPError as e:
            status = e.code
        check(status == 401, "HTTPS without the token: 401", f"got {status}")
    with Served(a.bin, a.workspace, work / "anywhere", config_text=CONFIG, args=["--host", "0.0.0.0"]) as s:
        s.url = s.url.replace("0.0.0.0", "127.0.0.1")
        check(s.token != "", "--host 0.0.0.0 asks for a token")
        check(s.request("GET", "/api/workspace")[0] == 200, "--host 0.0.0.0: by address with the token, 200")
        check(s.request("GET", "/api/workspace", token=False)[0] == 401, "--host 0.0.0.0: without it, 401")
        check(s.request("GET", "/api/workspace", headers={"Host": "evil.example"})[0] == 403,
              "--host 0.0.0.0: a DNS name not allowed, 403")
    log = (work / "anywhere" / "serve.log").read_text()
    check("in clear" in log and "--tls-cert" in log, "beyond loopback without TLS: a warning that the CT crosses in clear",
          log[-300:])


IDENTIFIERS = [b"DOE^JANE", b"Doe^Jane", b"PID-7713-XQ", b"19470312", b"20240517", b"ACC-99137"]


def patient_cases(a, work):
    try:
        import pydicom  # noqa: F401
    except ImportError:
        print("skip patient identifiers: no pydicom (python3-pydicom)", flush=True)
        return
    d = (work / "dicom").resolve()
    shutil.rmtree(d, ignore_errors=True)
    d.mkdir(parents=True)
    oracle = Path(__file__).resolve().parent.parent / "oracles" / "write_dicom.py"
    made = subprocess.run([sys.executable, str(oracle), str(Path(a.workspace) / "phantom" / "ct.nii.gz"),
                           str(d / "series"), "--patient-name", "Doe^Jane", "--patient-id", "PID-7713-XQ",
                           "--birth-date", "19470312", "--study-date", "20240517", "--accession", "ACC-99137"],
                          capture_output=True, text=True)
    check(made.returncode == 0, "the phantom's CT written as a DICOM series naming a patient", made.stderr[-300:])
    config = (f"workspace: ws\nthreads: 1\ninput:\n  ct: {d / 'series'}\ntargets:\n  points: []\n"
              "planner:\n  time_limit: 1\n")
    with Served(a.bin, work / "empty", d / "serve", config_text=config) as s:
        answers = []
        ws = s.get("/api/workspace")
        answers.append(json.dumps(ws).encode())
        grid = ws["grid"]["size"]
        centre = [ws["grid"]["index_to_lps"][r * 4 + 3] + sum(ws["grid"]["index_to_lps"][r * 4 + c] * grid[c] / 2
                                                            for c in range(3)) for r in range(3)]
        for path in ["/", "/station.js", "/api/plans", "/api/slice/axial/10", "/api/slice/coronal/20",
                     "/api/mesh/airways", "/api/mesh/lungs", "/api/volume/lungs", "/api/volume/airways",
                     "/api/volume/vessels"]:
            status, body, _ = s.request("GET", path)
            answers.append(gzip.decompress(body) if body[:2] == b"\x1f\x8b" else body)
        status, body, _ = s.request("POST", "/api/plan", {"target": centre, "first_only": True})
        answers.append(body)
        if status == 200:
            answers.append(s.request("GET", "/api/plan/" + json.loads(body)["id"])[1])
        leaked = [i.decode() for i in IDENTIFIERS if any(i in x for x in answers)]
        check(not leaked, "no answer of the API carries the patient's name, ID, dates or accession", str(leaked))
        seg = sorted(Path(d / "serve" / "ws").rglob("lungs.nii.gz"))
        check(bool(seg), "the server segmented the DICOM series first")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--work", required=True)
    a = ap.parse_args()
    work = Path(a.work)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    (work / "empty").mkdir()
    with Served(a.bin, a.workspace, work / "main", config_text=CONFIG) as s:
        s.port = int(s.url.rstrip("/").rsplit(":", 1)[1])
        nodule = s.get("/api/workspace")["nodules"][0]["lps"]
        token_cases(s, nodule)
        site_cases(s, nodule)
    log_names_refusals(work / "main")
    option_cases(a, work)
    tls_cases(a, work)
    patient_cases(a, work)
    print(f"{len(FAILURES)} failure(s)")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
