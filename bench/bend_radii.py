#!/usr/bin/python3
"""The sharpest bend of each found plan's bronchoscope path, measured independently of lungplan.

    /usr/bin/python3 bench/bend_radii.py RESULTS_DIR [RESULTS_DIR ...]

Each RESULTS_DIR is a bench/experiments.py folder (plans/<variant>/s<seed>/<id>.json) or a
workspace's plans/ folder. The bend at a pose is the radius of the circle through the path's
points 2 mm before and after it along the path (the path continued straight along the tip's axis
beyond the tip), as docs/planner.md defines it; per folder it prints the plans' sharpest bends:
the least, the median and the largest.
"""

import glob
import json
import statistics
import sys

import numpy as np

HALF_WINDOW_MM = 2.0


def radii(points, axis):
    p = np.asarray(points, float)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])

    def at(t):
        if t >= s[-1]:
            return p[-1] + (t - s[-1]) * axis
        i = int(np.searchsorted(s, t, side="right"))
        f = (t - s[i - 1]) / max(s[i] - s[i - 1], 1e-12)
        return p[i - 1] + f * (p[i] - p[i - 1])

    out = []
    for i in range(len(p)):
        if s[i] < HALF_WINDOW_MM:
            continue
        a, b, c = at(s[i] - HALF_WINDOW_MM), p[i], at(s[i] + HALF_WINDOW_MM)
        twice_area = np.linalg.norm(np.cross(b - a, c - a))
        out.append(np.inf if twice_area < 1e-12 else
                   np.linalg.norm(b - a) * np.linalg.norm(c - b) * np.linalg.norm(c - a) / (2 * twice_area))
    return out


def sharpest(plan):
    """Poses are 4x4 transforms, row by row: the position is the last column, the axis the third."""
    poses = plan["stages"]["bronchoscope"]
    points = [[q[3], q[7], q[11]] for q in poses]
    axis = np.array([poses[-1][2], poses[-1][6], poses[-1][10]], float)
    return min(radii(points, axis / np.linalg.norm(axis)), default=np.inf)


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for folder in sys.argv[1:]:
        files = glob.glob(folder + "/plans/*/s*/*.json") or glob.glob(folder + "/*.json")
        bends = []
        for f in files:
            j = json.load(open(f))
            if isinstance(j, dict) and j.get("status") == "found" and "bronchoscope" in j.get("stages", {}):
                bends.append(sharpest(j))
        if not bends:
            print(f"{folder}: no found plan with a bronchoscope")
            continue
        print(f"{folder}: {len(bends)} plans, sharpest bend least {min(bends):.1f} mm, median "
              f"{statistics.median(bends):.1f} mm, largest {max(bends):.1f} mm")


if __name__ == "__main__":
    main()
