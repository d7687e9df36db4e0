#!/usr/bin/python3
"""The robustness margins (planner/margin.hpp) of the found plans in results folders.

    /usr/bin/python3 bench/plan_margins.py RESULTS_DIR [RESULTS_DIR ...]

Each RESULTS_DIR is a bench/experiments.py folder (plans/<variant>/s<seed>/<id>.json) or a
workspace's plans/ folder. Per folder: how many found plans carry a margin, the median, least and
largest margin of the tube's base (mm) and of its direction (degrees), how many plans a shot
reaches from their own needle start, and the time the margins took.
"""

import glob
import json
import statistics
import sys


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for folder in sys.argv[1:]:
        files = (glob.glob(folder + "/plans/*/s*/*.json") or glob.glob(folder + "/s*/*.json")
                 or glob.glob(folder + "/*.json"))
        margins = []
        for f in files:
            j = json.load(open(f))
            if isinstance(j, dict) and j.get("status") == "found" and "margin" in j.get("details", {}):
                margins.append(j["details"]["margin"])
        if not margins:
            print(f"{folder}: no found plan with a margin")
            continue
        base = [m["base_mm"] for m in margins]
        turn = [m["direction_deg"] for m in margins]
        own = sum(1 for m in margins if m.get("own_start_shot"))
        times = [m["time_s"] for m in margins]
        print(f"{folder}: {len(margins)} plans; the tube's base: median {statistics.median(base):.1f} mm "
              f"(least {min(base):.1f}, largest {max(base):.1f}); its direction: median {statistics.median(turn):.1f} deg "
              f"(least {min(turn):.1f}, largest {max(turn):.1f}); a shot from the plan's own start: {own}; "
              f"time per plan: mean {statistics.mean(times) * 1000:.2f} ms, largest {max(times) * 1000:.2f} ms")


if __name__ == "__main__":
    main()
