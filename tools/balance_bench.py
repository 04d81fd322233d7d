"""The moving-mass benchmark of the load balancing (docs/balance.md): the 2D collapse
(options/collapse_2d.opts) on R ranks with and without -mpm_balance_interval, the ranks'
particle imbalance (largest / mean) over the run and the wall time.

    .venv/bin/python tools/balance_bench.py [--ranks 2,4] [--h 0.0025] [--final-time 0.5]
        [--interval 50] [--tolerance 1.1] [--weights particles,time]

Each configuration runs as its own mpiexec job, one after the other (the ratio of two
runs of one invocation is the figure: this machine is shared).  With more ranks than
cores (4 on 2) the ranks are oversubscribed: their wall times measure the waiting for the
busiest rank, not the speed of a cluster.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(ranks, h, final_time, balance, out):
    args = ["mpiexec", "-n", str(ranks), sys.executable, "-m", "petscmpm", "-options_file",
            "options/collapse_2d.opts", "-mpm_h", str(h), "-mpm_final_time", str(final_time),
            "-mpm_monitor", "0", "-mpm_summary", out]
    if balance:
        args += ["-mpm_balance_interval", str(balance[0]), "-mpm_balance_tolerance",
                 str(balance[1]), "-mpm_balance_weight", balance[2]]
    else:  # the imbalance of the even split, measured (every 50 steps, never acted on)
        args += ["-mpm_balance_interval", "50", "-mpm_balance_tolerance", "1e9"]
    subprocess.run(args, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    with open(out) as fh:
        return json.load(fh)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ranks", default="2,4")
    ap.add_argument("--h", type=float, default=0.0025)
    ap.add_argument("--final-time", type=float, default=0.5)
    ap.add_argument("--interval", type=int, default=50)
    ap.add_argument("--tolerance", type=float, default=1.1)
    ap.add_argument("--weights", default="particles,time")
    a = ap.parse_args(argv)
    print("| ranks | balancing | particles | steps | particles max / mean: mean, max over the "
          "run | Material phase max / min rank | rebalances (wall) | wall [s] | speed-up |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for r in (int(v) for v in a.ranks.split(",")):
            base = None
            for bal in [None] + [(a.interval, a.tolerance, w) for w in a.weights.split(",")]:
                s = run(r, a.h, a.final_time, bal, os.path.join(tmp, "s.json"))
                b = s["balance"]
                # the imbalance the steps ran with: after a rebalance, its new value
                seen = [h["after"] if h["after"] is not None else h["imbalance"]
                        for h in b["history"]]
                base = base or s["wall_time_s"]
                what = (f"{bal[2]}, every {bal[0]} steps, tolerance {bal[1]}" if bal
                        else "off")
                mat = s["phase_time_s"]["Material"] / max(s["phase_time_min_s"]["Material"],
                                                          1e-9)
                print(f"| {r} | {what} | {s['particles']} | {s['steps']} | "
                      f"{sum(seen) / len(seen):.2f} / {max(seen):.2f} | {mat:.2f} | "
                      f"{b['rebalances']} ({b['rebalance_wall_s']:.2f} s) | "
                      f"{s['wall_time_s']:.1f} | {base / s['wall_time_s']:.2f} |", flush=True)


if __name__ == "__main__":
    main()
