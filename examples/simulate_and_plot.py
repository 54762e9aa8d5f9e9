"""Simulate the designed sliding-mode controller on the nonlinear robot; plot and animate it.

    python examples/simulate_and_plot.py [OUT]      # writes OUT/response.png and OUT/robot.gif
"""

import sys
from pathlib import Path

import twip_codegen as twip
from twip_codegen.sim.animation import animate
from twip_codegen.sim.metrics import response_metrics


def main(out="example-output"):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = twip.load_robot("nxtway-gs")
    plant = twip.Plant(robot, "physics")                       # nonlinear free-body model
    ctrl = twip.SlidingMode.design(twip.Plant(robot, "physics-linear"))
    res = twip.simulate(plant, ctrl, [0, 0.1, 0, 0, 0, 0], t_end=10.0, dt=1e-3)
    metrics = response_metrics(res)
    print(f"fell: {res.fell}; settling times (s): position {metrics['position_settling_time']:.2f}, "
          f"speed {metrics['speed_settling_time']:.2f}, angle {metrics['angle_settling_time']:.2f}; "
          f"max |V| {metrics['max_voltage']:.2f} V")
    res.plot(title="designed sliding mode, NXTway-GS", u_max=ctrl.u_max).savefig(out / "response.png", dpi=100)
    animate(res, robot, out / "robot.gif", title=f"{ctrl.name} on the nonlinear NXTway-GS")
    print(f"wrote {out / 'response.png'} and {out / 'robot.gif'}")
    return {"result": res, "metrics": metrics, "files": [out / "response.png", out / "robot.gif"]}


if __name__ == "__main__":
    main(*sys.argv[1:])
