"""
python-control and MATLAB
=========================

The robot and its controllers in python-control, and a MATLAB file for Simulink.

- ``Plant.to_nlsys()``: the nonlinear model as a ``NonlinearIOSystem`` (linearised here by
  python-control and compared with the generated Jacobian);
- ``controller_iosys``: the compiled LQR law as a sampled I/O system, closed around the exact ZOH
  discretisation of the linear plant, compared with the toolkit's own simulation;
- ``Result.to_timeresponse()`` and ``Result.to_dict()``; ``save_mat`` for MATLAB.

::

    python examples/python_control_interop.py [OUT]  # writes OUT/twip.mat and OUT/timeresponse.png
"""

import sys
from pathlib import Path

import control
import numpy as np

import twip_codegen as twip
from twip_codegen.sim.interop import UNITS, controller_iosys, save_mat


def main(out="example-output"):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = twip.load_robot("nxtway-gs")
    linear = twip.Plant(robot, "physics-linear")
    nonlinear = twip.Plant(robot, "physics").to_nlsys()
    A_fd = control.linearize(nonlinear, np.zeros(6), np.zeros(2)).A
    A, _ = linear.linearize()
    jacobian_error = float(np.abs(A_fd - A).max() / np.abs(A).max())
    print(f"python-control's finite-difference A against the generated one: {jacobian_error:.1e} (relative)")

    dt, x0 = 1e-3, np.array([0, 0.1, 0.02, 0, 0.1, 0])
    lqr = twip.LQR(linear)
    loop = control.interconnect([control.c2d(linear.to_statespace(), dt, "zoh"), controller_iosys(lqr, dt)],
                                inplist=[], outlist=list(nonlinear.state_labels))
    T = np.arange(3001) * dt
    theirs = control.input_output_response(loop, T, 0, X0=x0)
    ours = twip.simulate(linear, lqr, x0, t_end=3.0, dt=dt, substeps=10)
    loop_error = float(np.abs(theirs.outputs.T - ours.x).max() / np.abs(ours.x).max())
    print(f"closed loop, python-control (ZOH) against twip.simulate (RK4): {loop_error:.1e} (relative)")

    response = ours.to_timeresponse(title="LQR on the linear model", sysname="LQR loop")
    fig = response.plot().figure                  # python-control draws with pyplot: states, then inputs
    fig.set_size_inches(8, 10)
    for ax in fig.axes:                           # the signal's name and its unit
        name = ax.get_ylabel()
        ax.set_ylabel(f"{name} ({UNITS[name]})", fontsize=8)
    fig.align_ylabels()
    fig.text(0.5, 0.02, "python-control's plot of twip.simulate's LQR run on the linear model (RK4, 10 substeps per "
             "1 ms period): the six states, then the two motor voltages.", ha="center", fontsize=8, wrap=True)
    fig.savefig(out / "timeresponse.png", dpi=80)
    import matplotlib.pyplot as plt
    plt.close(fig)
    signals = ours.to_dict()
    print(f"signals: {', '.join(f'{k} [{u}]' for k, u in signals['units'].items())}")
    save_mat(out / "twip.mat", results={"lqr": ours}, plants={"linear": linear}, controllers={"lqr": lqr})
    print(f"wrote {out / 'twip.mat'} (MATLAB: load('twip.mat'); sys = ss(linear.A, linear.B, linear.C, linear.D))")
    return {"jacobian_error": jacobian_error, "loop_error": loop_error, "response": response, "figure": fig,
            "files": [out / "twip.mat", out / "timeresponse.png"]}


if __name__ == "__main__":
    outcome = main(*sys.argv[1:])
