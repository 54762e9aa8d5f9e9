"""Design and compare: sliding mode (designed and the paper's printed surface) and LQR, on the
NXTway-GS and on robots with every parameter off by up to +-20 %.

    python examples/compare_controllers.py [OUT]    # prints a table, writes OUT/comparison.png
"""

import sys
from pathlib import Path

import numpy as np

import twip_codegen as twip
from twip_codegen.sim.metrics import response_metrics


def controllers(design):
    return {"smc-designed": twip.SlidingMode.design(design), "smc-paper": twip.SlidingMode.paper(design),
            "lqr": twip.LQR(design)}


def main(out="example-output", samples=5, seed=0):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    nominal = twip.load_robot("nxtway-gs")
    rng = np.random.default_rng(seed)
    keys = [k for k in nominal.parameters if k not in ("gravity", "gear_ratio")]
    robots = {"nominal": nominal}
    for i in range(samples):
        robots[f"sample {i}"] = nominal.scaled(dict(zip(keys, rng.uniform(0.8, 1.2, len(keys)).tolist())))
    design = twip.Plant(nominal, "physics-linear")              # designed once, on the nominal robot
    table = {}
    for name, ctrl in controllers(design).items():
        results = [twip.simulate(twip.Plant(r), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=10.0) for r in robots.values()]
        table[name] = [response_metrics(r) for r in results]
        if name == "smc-designed":
            fig = results[0].plot(title="designed SMC on the nominal robot")
    print(f"{'controller':14s}" + "".join(f"{r:>12s}" for r in robots) + "   (angle settling time, s)")
    for name, rows in table.items():
        print(f"{name:14s}" + "".join(f"{'fell' if m['fell'] else format(m['angle_settling_time'], '.2f'):>12s}"
                                      for m in rows))
    fig.savefig(out / "comparison.png", dpi=100)
    return {"metrics": table, "robots": list(robots)}


if __name__ == "__main__":
    main(*sys.argv[1:])
