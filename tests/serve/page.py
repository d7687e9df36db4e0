#!/usr/bin/python3
"""The planning station's page in headless Chromium, over the DevTools protocol, against a real
`lungplan serve` on a copy of the small phantom's workspace.

    /usr/bin/python3 tests/serve/page.py --bin build/bin --workspace SMALL_WS --work DIR

It clicks a nodule on the axial slice, waits for the verified plan, and checks that the plan's three
stages are drawn in the slice and in 3D (pixels of each stage's colour) and that the numbers shown
are the API's plan's; then drags the target a few voxels and sees a new plan for the new point;
switches to the config's other robot (a variant with a thinner bronchoscope and a longer needle,
prepared by the server in a workspace of its own) and sees the target replanned for it; saves the
plans (each robot's workspace's plan stage then holds its own, the manifest saying they came from
serve); and stops the server (exit 143). No console error is allowed. The screenshots stay in DIR
(page.png after the first plan, dragged.png after the second).
"""

import argparse
import io
import json
import socket
import struct
import sys
import threading
from pathlib import Path

import numpy as np
import skimage.io

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "review"))
from chromium import Browser  # noqa: E402
from common import Served  # noqa: E402

STAGE_RGB = {"bronchoscope": (0x3C, 0xC4, 0x7C), "tube": (0xFF, 0xD2, 0x3F), "needle": (0xFF, 0x4F, 0xA3)}
FAILURES = []


def check(ok, what):
    print(("ok   " if ok else "FAIL ") + what)
    if not ok:
        FAILURES.append(what)


def pixels(png, box, rgb, tol=40):
    img = skimage.io.imread(io.BytesIO(png))[..., :3].astype(int)
    x, y, w, h = (int(round(v)) for v in box)
    crop = img[max(0, y):y + h, max(0, x):x + w]
    return int((np.abs(crop - np.array(rgb)).max(axis=-1) <= tol).sum())


class IgtlReceiver:
    """An OpenIGTLink server that takes every message sent to it: (type, device) of each."""

    def __init__(self):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.port = self.sock.getsockname()[1]
        self.messages, self.lock = [], threading.Lock()
        threading.Thread(target=self.accept, daemon=True).start()

    def accept(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self.read, args=(conn,), daemon=True).start()

    def read(self, conn):
        def exactly(n):
            data = b""
            while len(data) < n:
                chunk = conn.recv(n - len(data))
                if not chunk:
                    return None
                data += chunk
            return data

        with conn:
            while (head := exactly(58)) is not None:
                _, kind, device, _, size, _ = struct.unpack(">H12s20sQQQ", head)
                if exactly(size) is None:
                    return
                with self.lock:
                    self.messages.append((kind.rstrip(b"\0").decode(), device.rstrip(b"\0").decode()))


def first_reachable(s, nodules):
    for n in nodules:
        p = s.post("/api/plan", {"target": n["lps"], "time_limit": 2, "first_only": True, "id": "probe-" + n["id"]})
        if p["status"] == "found":
            return n
    return None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--workspace", required=True, help="a workspace prepared through reach (the small phantom's)")
    ap.add_argument("--work", required=True)
    ap.add_argument("--chromium", default="chromium")
    a = ap.parse_args()
    work = Path(a.work)
    igtl = IgtlReceiver()  # the plans also go to an OpenIGTLink server (lungplan serve --igtl)
    config = ("workspace: ws\ninput:\n  phantom: {seed: 3, preset: small}\nplanner:\n  time_limit: 2\n"
              "robots:\n  thin: {bronchoscope_diameter_mm: 4, needle_max_length_mm: 150}\n")
    with Served(a.bin, a.workspace, work, config_text=config, args=["--igtl", f"127.0.0.1:{igtl.port}"]) as s:
        ws = s.get("/api/workspace")
        check([r["name"] for r in ws["robots"]] == ["default", "thin"],
              f"the workspace lists the config's robot and its variant ({[r['name'] for r in ws['robots']]})")
        thin_ws = s.ws / "robots" / "thin"
        check((thin_ws / "reach/manifest.json").exists() and (thin_ws / "segmentation/manifest.json").exists(),
              "the variant's workspace was prepared through reach from the config's")
        nodule = first_reachable(s, ws["nodules"])
        check(nodule is not None, "some nodule of the small phantom has a plan (POST /api/plan)")
        if nodule is None:
            return 1
        with Browser(1500, 900, a.chromium) as b:
            b.navigate(s.page_url)
            check(b.wait_for("window.station && window.station.ready === true", 90), "the page loads its slices")
            check(b.evaluate(f"document.querySelector('#nodules a[data-id=\"{nodule['id']}\"]') !== null"),
                  f"{nodule['id']} is in the page's list")
            # The views move to the nodule's slices (as the list's entry does, without planning).
            b.evaluate(f"window.station.show({json.dumps(nodule['lps'])})")
            x, y = b.evaluate(f"window.station.pixelOf('axial', {json.dumps(nodule['lps'])})")
            b.mouse("mousePressed", x, y)
            b.mouse("mouseReleased", x, y)
            check(b.wait_for("window.station.done >= 1", 60), "a click on the axial slice gets a plan (done)")
            plan = b.evaluate("window.station.plan")
            check(plan is not None and plan["status"] == "found",
                  f"the plan to the clicked point is found ({plan and plan.get('status')})")
            if not plan or plan["status"] != "found":
                return 1
            check(b.wait_for("window.station.meshes === true", 60), "the 3D scene gets its anatomy")
            png = b.screenshot()
            (work / "page.png").write_bytes(png)
            api = s.get(f"/api/plan/{plan['id']}")
            for key in ("status", "cost", "lengths_mm", "stages", "target"):
                check(api[key] == plan[key], f"the page's plan has the API's {key}")
            shown = b.evaluate("window.station.numbers()")
            check(shown.get("needle_mm") == f"{api['lengths_mm']['needle']:.1f} mm",
                  f"the needle's length shown ({shown.get('needle_mm')}) is the API's")
            check(shown.get("tube_mm") == f"{api['lengths_mm']['tube']:.1f} mm",
                  f"the tube's length shown ({shown.get('tube_mm')}) is the API's")
            check(shown.get("cost") == f"{api['cost']:.3f}", f"the cost shown ({shown.get('cost')}) is the API's")
            check("margin" in shown, f"the margin is shown ({shown.get('margin')})")
            off = np.linalg.norm(np.array(plan["target"]) - np.array(nodule["lps"]))
            check(off < 2.0, f"the plan's target is the clicked point ({off:.2f} mm from the nodule's centre)")
            axial = b.evaluate("window.station.box('axial')")
            view3d = b.evaluate("window.station.box('view')")
            for stage, rgb in STAGE_RGB.items():
                n2, n3 = pixels(png, axial, rgb), pixels(png, view3d, rgb)
                check(n2 >= 5, f"the {stage} is drawn in the axial slice ({n2} pixels)")
                check(n3 >= 20, f"the {stage} is drawn in 3D ({n3} pixels)")
            # Drag the target four pixels right and two down, then release.
            b.mouse("mousePressed", x, y)
            for t in (1, 2, 3, 4):
                b.mouse("mouseMoved", x + t, y + t / 2)
            b.mouse("mouseReleased", x + 4, y + 2)
            check(b.wait_for("window.station.done >= 2", 60), "dragging the target gets a new plan")
            moved = b.evaluate("window.station.plan")
            (work / "dragged.png").write_bytes(b.screenshot())
            check(moved["id"] != plan["id"], f"the new plan is another ({moved['id']} after {plan['id']})")
            shift = np.linalg.norm(np.array(moved["target"]) - np.array(plan["target"]))
            check(0.5 < shift < 10, f"its target moved with the drag ({shift:.2f} mm)")
            # The other robot: the target is planned again, for it.
            b.evaluate("(() => { const s = document.getElementById('robot'); s.value = 'thin';"
                       " s.dispatchEvent(new Event('change')); })()")
            check(b.wait_for("window.station.done >= 3", 60), "choosing the other robot replans the target")
            thin = b.evaluate("window.station.plan")
            check(thin["robot"]["bronchoscope_diameter_mm"] == 4 and thin["robot"]["needle_max_length_mm"] == 150,
                  f"the new plan is the thin robot's ({thin['robot']})")
            check(b.evaluate("window.station.numbers()").get("robot") == "thin", "the numbers name the robot")
            (work / "thin.png").write_bytes(b.screenshot())
            errors = b.errors()
            check(not errors, f"no console errors ({errors[:3]})")
        with igtl.lock:
            got = set(igtl.messages)
        for kind, device in (("POINT", "serve-1:target"), ("TRAJ", "serve-1:traj"), ("POLYDATA", "serve-1:needle"),
                             ("POLYDATA", "serve-1:tube"), ("POLYDATA", "serve-1:scope"), ("TRANSFORM", "serve-1:pose0"),
                             ("POINT", "serve-2:target")):
            check((kind, device) in got, f"OpenIGTLink got {kind} {device} (--igtl)")
        saved = s.post("/api/save", {"ids": [plan["id"], moved["id"], thin["id"]]})
        check(saved["saved"] == 3, f"the three plans are saved ({saved})")
        places = {w["robot"]: w["saved"] for w in saved.get("workspaces", [])}
        check(places == {"default": 2, "thin": 1}, f"each in its robot's workspace ({places})")
        check((thin_ws / f"plans/{thin['id']}.json").exists() and not (s.ws / f"plans/{thin['id']}.json").exists(),
              "the thin robot's plan is in its workspace's plan stage, not the config's")
        manifest = json.loads((s.ws / "plans/manifest.json").read_text())
        check(manifest["report"].get("source") == "lungplan serve", "the plan stage's manifest says they came from serve")
        check((s.ws / f"plans/{plan['id']}.json").exists() and (s.ws / "plans/summary.csv").exists(),
              "the plan files and summary.csv are in the workspace")
        code = s.stop()
        check(code == 143, f"SIGTERM ends the server with 143 (got {code})")
        left = [p.name for p in s.ws.rglob("*") if ".tmp" in p.name or p.name.startswith(".lungplan-writing")]
        check(not left, f"nothing half-written left behind ({left})")
    print(f"{len(FAILURES)} failed")
    return 1 if FAILURES else 0


if __name__ == "__main__":
    sys.exit(main())
