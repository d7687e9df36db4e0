#!/usr/bin/python3
"""Where the piercing tubes of found plans start: the airway branch of each plan's tube base.

    /usr/bin/python3 bench/tube_starts.py --workspace out/med-mpd-p5 --results bench/results/med-mpd-p5

For every found plan of every variant (RESULTS/plans/<variant>/s<seed>/<id>.json), the airway
edge its bronchoscope stops in (details.airway_edge) is looked up in the workspace's airway tree
and classed by its lumen radius, which unlike the tree's generation count is not inflated by
spurs: trachea and main bronchi (radius at least 4 mm), lobar (2.5 to 4 mm), segmental and beyond
(under 2.5 mm). Prints a Markdown table per variant, and the tube's length outside the lung.
"""

import argparse
import json
from collections import Counter
from pathlib import Path


def kind(radius):
    if radius >= 4.0:
        return "trachea or main bronchus (r >= 4 mm)"
    if radius >= 2.5:
        return "lobar (2.5-4 mm)"
    return "segmental or beyond (< 2.5 mm)"


KINDS = ["trachea or main bronchus (r >= 4 mm)", "lobar (2.5-4 mm)", "segmental or beyond (< 2.5 mm)"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--workspace", required=True)
    ap.add_argument("--results", required=True)
    a = ap.parse_args()
    tree = json.loads((Path(a.workspace) / "skeleton/airway_tree.json").read_text())
    radius = {e["id"]: float(e["radius_mm"]) for e in tree["edges"]}
    print("| variant | plans | " + " | ".join(KINDS) + " | tube outside the lung, mean / max (mm) |")
    print("| --- | --- | " + " | ".join("---" for _ in KINDS) + " | --- |")
    for vdir in sorted(p for p in (Path(a.results) / "plans").iterdir() if p.is_dir()):
        counts, outside = Counter(), []
        for f in vdir.glob("s*/*.json"):
            j = json.loads(f.read_text())
            if j.get("status") != "found":
                continue
            d = j.get("details", {})
            edge = d.get("airway_edge")
            if edge is None or edge not in radius:
                continue
            counts[kind(radius[edge])] += 1
            outside.append(float(d.get("verification", {}).get("tube_outside_lung_mm", 0.0)))
        n = sum(counts.values())
        if not n:
            continue
        cells = [f"{counts[k]} ({100 * counts[k] / n:.0f} %)" for k in KINDS]
        print(f"| {vdir.name} | {n} | " + " | ".join(cells) +
              f" | {sum(outside) / len(outside):.1f} / {max(outside):.1f} |")


if __name__ == "__main__":
    main()
