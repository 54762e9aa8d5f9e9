"""One source for the runtime's defaults: every command and API entry reads them here.

What a user gets without flags: the sliding-mode laws on the robust surface (designed over a
+-``DEFAULT_SPREAD`` box at ``DEFAULT_RATE``), the same in ``simulate``, ``export``, ``report``,
``robustness`` and ``design``; the design rules' constants (Bryson's scales, the paper's reaching
law); the scenario settings of the comparison and of the disturbance margins.

The paper's constants (Section III) are printed with wrong signs: ``delta = -0.4376`` and
``rho = -0.1710``, although its text calls both positive.  The runtime names them for what they
are, the boundary layer and the reaching gain of the reaching law (22), and uses their magnitudes.
"""

from __future__ import annotations

__all__ = ["PAPER_SURFACE",  # noqa: F822 (made on first use by __getattr__)
           "PAPER_BOUNDARY_LAYER", "PAPER_REACHING_GAIN", "DEFAULT_X0",
           "DEFAULT_POLES", "DEFAULT_YAW_POLE", "DEFAULT_REACHING_GAIN", "DEFAULT_BOUNDARY_LAYER",
           "DEFAULT_DT", "DEFAULT_RATE", "DEFAULT_SURFACE", "DEFAULT_SPREAD", "DEFAULT_T_END",
           "REPORT_T_END", "PLANT_DT", "SURFACES", "LQR_STATE_SCALE", "LQR_INTEGRAL_SCALE", "LQR_INTEGRAL_TIME",
           "SCENARIO_SETTINGS",
           "BOX_SAMPLES", "BOX_SEED", "RATES", "NOISE", "MARGIN_SETTINGS", "NEVER"]

#: how a settling time that never came (``inf`` in JSON) is written wherever a user reads it: the
#: terminal (simulate, report), report.md's tables and the paper's "Infinite" of Table II
NEVER = "never"

# Section III of the paper, as printed: the sliding surface C = [Ca; Cb] and the reaching law's
# constants with their printed (wrong) signs.
# PAPER_SURFACE, the (2, 6) numpy array, is made on first use (see __getattr__ at the end): this
# module does not import numpy, so that `twip robots` starts without it.
_PAPER_SURFACE = ((7.7265, 1.3914, 14.2175, 0.5106, -93.6363, 57.3035),
                  (12.0834, 2.3828, 38.8247, 1.6601, -446.5253, 150.5571))
PAPER_BOUNDARY_LAYER = -0.4376   # the paper's "delta"
PAPER_REACHING_GAIN = -0.1710    # the paper's "rho"

# The paper's initial condition: "for speed, the starting point has been chosen at 0.1".
DEFAULT_X0 = (0.0, 0.1, 0.0, 0.0, 0.0, 0.0)

# Default sliding poles of the forward/pitch surface (1/s) and of the yaw surface.
DEFAULT_POLES = (-3.13, -1.74 + 3.13j, -1.74 - 3.13j)
DEFAULT_YAW_POLE = -2.0
# Reaching law (22) of the designed surface: the magnitudes of the paper's constants.
DEFAULT_REACHING_GAIN = abs(PAPER_REACHING_GAIN)
DEFAULT_BOUNDARY_LAYER = abs(PAPER_BOUNDARY_LAYER)

# Controller rate, Hz, and its period, s: simulations, integrators of stateful laws, firmware.
DEFAULT_RATE = 1000.0
DEFAULT_DT = 1.0 / DEFAULT_RATE
# The sliding surface of smc, ismc and sta in every command (--surface): the robust design over
# a +-DEFAULT_SPREAD box of every uncertain parameter at the run's rate and voltage limit.
SURFACES = ("robust", "designed", "paper")
DEFAULT_SURFACE = "robust"
DEFAULT_SPREAD = 0.2
# The longest RK4 step of the studies' runs (margins, comparison, robustness), s: their accuracy
# floor on top of the stiffness rule (twip_codegen.sim.simulate.integration_substeps).
PLANT_DT = 1e-3
# Durations, s: simulate / export / robustness runs, and the report's Table II.
DEFAULT_T_END = 10.0
REPORT_T_END = 20.0

# Bryson's rule for the LQR and LQI weights: the acceptable size of each state
# (Xr m, Xr_dot m/s, theta_p rad, theta_p_dot rad/s, delta rad, delta_dot rad/s) and of the LQI's
# integrals of Xr (m s) and delta (rad s); the input's is the voltage limit (R = I / u_max^2).
# An integral's acceptable size is its state's held for LQR_INTEGRAL_TIME (0.2 s: chosen so that
# the LQI settles position, speed and angle within 3 s from the paper's x0, as the LQR does; with
# 1 s its position took 4.65 s on the NXTway-GS).
LQR_STATE_SCALE = (0.1, 0.5, 0.1, 1.0, 0.2, 1.0)
LQR_INTEGRAL_TIME = 0.2
LQR_INTEGRAL_SCALE = (LQR_STATE_SCALE[0] * LQR_INTEGRAL_TIME, LQR_STATE_SCALE[4] * LQR_INTEGRAL_TIME)

# The comparison's scenarios (comparison.py): a matched offset (step, sinusoid) and a push.
SCENARIO_SETTINGS = {"t_end": 8.0, "tail": 2.0, "offset_volts": 1.0, "offset_step_at": 1.0,
                     "offset_sine_hz": 2.0, "push_newton": 1.0, "push_at": 1.0, "push_duration": 0.1}
# The comparison's parameter box: robots and seed (its spread is DEFAULT_SPREAD).
BOX_SAMPLES, BOX_SEED = 200, 11
# Controller rates of the comparison, Hz, and its sensor noise (standard deviations, SI units,
# state order): encoder-like on Xr, gyro-like on the rates.
RATES = (1000.0, 500.0, 200.0)
NOISE = (1e-4, 1e-3, 1e-3, 1e-2, 1e-3, 1e-2)

# Disturbance margins (margins.py): disturbances start at `start` s from rest; a run "holds" if
# theta_p stays within pi/2 for `t_end` s; bisection to a relative bracket width `tolerance`,
# `candidates` runs per round (one batch).
MARGIN_SETTINGS = {"start": 1.0, "t_end": 6.0, "push_duration": 0.1, "pulses": (0.05, 0.1),
                   "tolerance": 0.01, "candidates": 8}


def __getattr__(name: str):
    if name == "PAPER_SURFACE":
        import numpy as np
        value = globals()[name] = np.array(_PAPER_SURFACE)
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
