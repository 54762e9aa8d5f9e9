"""
Compare controllers on robots that differ from the model
========================================================

Sliding mode on the robust surface (the default), on the designed surface (pole placement) and on
the paper's printed surface, and LQR: each designed once on the NXTway-GS preset, then run on the
preset and on robots with every parameter off by up to +-20 %. The table is the angle settling
time (2 % band) of each run, or ``fell``::

    python examples/compare_controllers.py [OUT]    # prints a table, writes OUT/comparison.png
"""

import sys
from pathlib import Path

import numpy as np

import twip_codegen as twip
from twip_codegen.sim.metrics import response_metrics


def controllers(design):
    """The rows of the comparison, named as ``twip report`` names them."""
    return {"smc-robust": twip.SlidingMode.robust(design, spread=0.2, rate=1000.0),
            "smc-designed": twip.SlidingMode.design(design), "smc-paper": twip.SlidingMode.paper(design),
            "lqr": twip.LQR(design)}


def main(out="example-output", samples=5, seed=0):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    nominal = twip.load_robot("nxtway-gs")
    rng = np.random.default_rng(int(seed))
    keys = [k for k in nominal.parameters if k not in ("gravity", "gear_ratio")]
    robots = {"nominal": nominal}
    for i in range(int(samples)):
        robots[f"sample {i}"] = nominal.scaled(dict(zip(keys, rng.uniform(0.8, 1.2, len(keys)).tolist())))
    design = twip.Plant(nominal, "physics-linear")              # designed once, on the nominal robot
    table, runs = {}, {}
    ctrls = controllers(design)
    for name, ctrl in ctrls.items():
        results = [twip.simulate(twip.Plant(r), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=10.0) for r in robots.values()]
        table[name] = [response_metrics(r) for r in results]
        runs[name] = results[0]
    print("angle settling time, s (2 % band), or fell")
    print(f"{'controller':14s}" + "".join(f"{r:>10s}" for r in robots))
    for name, rows in table.items():
        print(f"{name:14s}" + "".join(f"{'fell' if m['fell'] else format(m['angle_settling_time'], '.2f'):>10s}"
                                      for m in rows))
    fig = runs["smc-robust"].plot(title="smc-robust on the nominal robot", u_max=ctrls["smc-robust"].u_max)
    fig.savefig(out / "comparison.png", dpi=100)
    return {"metrics": table, "robots": list(robots), "figure": fig}


if __name__ == "__main__":
    outcome = main(*sys.argv[1:])
