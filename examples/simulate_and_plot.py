"""
Simulate, plot and animate
==========================

The recommended controller, sliding mode on the robust surface (``SlidingMode.robust``: designed
for sampled control at 1 kHz over every robot whose parameters are within +-20 % of the preset's),
on the nonlinear NXTway-GS, from a push of 0.1 m/s. Prints the settling times and the peak voltage
and writes a figure of the response and an animation of the robot::

    python examples/simulate_and_plot.py [OUT]      # writes OUT/response.png and OUT/robot.gif
"""

import sys
from pathlib import Path

import twip_codegen as twip
from twip_codegen.sim.animation import animate
from twip_codegen.sim.metrics import response_metrics


def main(out="example-output", t_end=10.0):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = twip.load_robot("nxtway-gs")
    plant = twip.Plant(robot, "physics")                       # the nonlinear free-body model
    design = twip.Plant(robot, "physics-linear")               # what the law is designed on
    ctrl = twip.SlidingMode.robust(design, spread=0.2, rate=1000.0)
    res = twip.simulate(plant, ctrl, [0, 0.1, 0, 0, 0, 0], t_end=float(t_end), dt=1e-3)
    metrics = response_metrics(res)
    print(f"fell: {res.fell}; settling times: position {metrics['position_settling_time']:.2f} s, "
          f"speed {metrics['speed_settling_time']:.2f} s, angle {metrics['angle_settling_time']:.2f} s; "
          f"peak voltage {metrics['max_voltage']:.2f} V")
    fig = res.plot(title="sliding mode on the robust surface, NXTway-GS", u_max=ctrl.u_max)
    fig.savefig(out / "response.png", dpi=100)
    animate(res, robot, out / "robot.gif", title=f"{ctrl.name} on the nonlinear NXTway-GS")
    print(f"wrote {out / 'response.png'} and {out / 'robot.gif'}")
    return {"result": res, "metrics": metrics, "figure": fig, "files": [out / "response.png", out / "robot.gif"]}


if __name__ == "__main__":
    outcome = main(*sys.argv[1:])
