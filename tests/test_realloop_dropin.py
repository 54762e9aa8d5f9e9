"""The drop-in as an owner runs it: ``twip export --api nxtosek`` compiled for the host and called
every period by an NXT bench written here, independently of the toolkit's sensor-level loop.

The bench shares nothing with ``csrc/runtime.c`` but the plant's equations (``Plant.rhs``): its
own integrator (RK4 with four steps per true period, the C loop takes one), its own sensors (the
HiTechnic gyro rounded to whole raw counts of 1 deg/s about an offset of 600 with 0.5 count rms
of noise, clamped to 0..1023; the motor encoders in whole degrees of the motor relative to the
body, floored; the battery at 8000 mV; PWM in whole per cent of nxtOSEK's full scale
``0.001089 mV - 0.625`` V), its own clock (the true period from call to call) and commands.

Before the real-loop design the default export (the robust SMC) fell at 4.2 ms, 4.5 ms and 5 ms,
with an 8 ms overrun every 10th period, and driven at +70 %, +100 % and -100 %; the LQR sat at
95 % PWM rms at rest.  Goal, for every exported law: up in every run with tilt rms at most
``max(0.5 deg, 3 x nxtOSEK's balancer in the same run)``; at rest PWM rms <= 6 % and tilt rms
<= 0.3 deg with one count of gyro noise.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.firmware.requests import ExportRequest, run_export

CC = shutil.which("cc") or shutil.which("gcc")
GYRO_OFFSET, GYRO_NOISE, BATTERY_MV = 600.0, 0.5, 8000.0
FULL_SCALE = 0.001089 * BATTERY_MV - 0.625         # V at 100 % PWM (nxtOSEK's battery model)
T_END, SETTLE, STEP_AT = 10.0, 2.0, 1.0            # s
TILT_MIN, TILT_FACTOR = 0.5, 3.0                   # deg rms, x nxtOSEK's
REST_PWM, REST_TILT = 6.0, 0.3                     # % rms, deg rms

#: (name, nominal period s, overrun period s or None, cmd_forward %, cmd_turn %)
RUNS = (("4.2 ms", 0.0042, None, 0, 0), ("4.5 ms", 0.0045, None, 0, 0), ("5 ms", 0.005, None, 0, 0),
        ("8 ms every 10th", 0.004, 0.008, 0, 0), ("forward +70 %", 0.004, None, 70, 0),
        ("forward +100 %", 0.004, None, 100, 0), ("backward -100 %", 0.004, None, -100, 0),
        ("turn +100 %", 0.004, None, 0, 100), ("5 ms, overruns, forward +100 %", 0.005, 0.008, 100, 0))


class DropIn:
    """A drop-in folder compiled as a host library: ``balance_init``, ``balance_control``."""

    def __init__(self, folder, build):
        if CC is None:
            pytest.fail("a C compiler (cc) is needed to build the drop-in for the host")
        lib = build / (folder.name + ".so")
        subprocess.run([CC, "-shared", "-fPIC", "-O2", "-std=c99", "-o", str(lib), *map(str, folder.glob("*.c")),
                        "-lm"], check=True, capture_output=True)
        self.lib = ctypes.CDLL(str(lib))
        f = ctypes.c_float
        self.lib.balance_control.argtypes = [f, f, f, f, f, f, f, ctypes.POINTER(ctypes.c_byte),
                                             ctypes.POINTER(ctypes.c_byte)]
        self.l, self.r = ctypes.c_byte(), ctypes.c_byte()

    def init(self):
        self.lib.balance_init()

    def __call__(self, fwd, turn, gyro, enc_l, enc_r):
        self.lib.balance_control(fwd, turn, gyro, GYRO_OFFSET, enc_l, enc_r, BATTERY_MV,
                                 ctypes.byref(self.l), ctypes.byref(self.r))
        return self.l.value, self.r.value


def bench(dropin: DropIn, plant, period, overrun, fwd, turn, noise=GYRO_NOISE, seed=3, t_end=T_END):
    """One run: ``(fell, tilt rms deg, PWM rms %)`` after :data:`SETTLE` s."""
    p = plant.robot.parameters
    r, half = p["wheel_radius"], 0.5 * p["track_width"]
    rng = np.random.default_rng(seed)
    dropin.init()
    x, t, k = np.zeros(6), 0.0, 0
    tilts, pwms = [], []
    d = np.zeros(3)
    while t < t_end:
        gyro = min(1023.0, max(0.0, float(np.round(math.degrees(x[3]) + GYRO_OFFSET + noise * rng.standard_normal()))))
        th_l, th_r = (x[0] - half * x[4]) / r, (x[0] + half * x[4]) / r
        enc_l, enc_r = math.floor(math.degrees(th_l - x[2])), math.floor(math.degrees(th_r - x[2]))
        on = t >= STEP_AT
        pl, pr = dropin(fwd if on else 0.0, turn if on else 0.0, gyro, enc_l, enc_r)
        u = np.array([pl, pr], float) / 100.0 * FULL_SCALE
        h = overrun if (overrun and (k + 1) % 10 == 0) else period
        dt = h / 4
        for _ in range(4):                         # RK4, four steps per true period
            k1 = plant.rhs(x, u, d)
            k2 = plant.rhs(x + dt / 2 * k1, u, d)
            k3 = plant.rhs(x + dt / 2 * k2, u, d)
            k4 = plant.rhs(x + dt * k3, u, d)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
        k += 1
        if not abs(x[2]) < math.pi / 2:
            return True, math.inf, math.inf
        if t >= SETTLE:
            tilts.append(x[2])
            pwms += [pl, pr]
    return False, math.degrees(float(np.sqrt(np.mean(np.square(tilts))))), float(np.sqrt(np.mean(np.square(pwms))))


@pytest.fixture(scope="module")
def plant():
    return twip.Plant("nxtway-gs", "physics")


def _export(tmp_path_factory, controller, uncertified=False):
    out = tmp_path_factory.mktemp("dropin") / controller
    run_export(ExportRequest(out=str(out), api="nxtosek", controller=controller, uncertified=uncertified))
    return DropIn(out, tmp_path_factory.mktemp("build"))


@pytest.fixture(scope="module")
def reference(tmp_path_factory, plant):
    """nxtOSEK's published balancer in every run of the bench (not certified: its published gains
    do not hold every robot of the +-20 % box, so it is written with uncertified)."""
    nxt = _export(tmp_path_factory, "nxtosek", uncertified=True)
    return {run[0]: bench(nxt, plant, *run[1:]) for run in RUNS}


@pytest.mark.parametrize("law", ["smc", "smc-linear", "ismc", "sta", "lqr", "lqi"])
def test_every_exported_law_holds_the_envelope_and_the_command_range_on_the_bench(tmp_path_factory, plant,
                                                                                   reference, law):
    dropin = _export(tmp_path_factory, law)
    fell, tilt, pwm = bench(dropin, plant, 0.004, None, 0, 0, noise=1.0)
    assert not fell and pwm <= REST_PWM and tilt <= REST_TILT, (law, "at rest", tilt, pwm)
    bad = []
    for name, *run in RUNS:
        fell, tilt, _ = bench(dropin, plant, *run)
        limit = max(TILT_MIN, TILT_FACTOR * reference[name][1])
        if fell or not tilt <= limit:
            bad.append((name, "fell" if fell else f"tilt rms {tilt:.2f} deg > {limit:.2f}"))
    assert not bad, (law, bad)


def test_the_bench_sees_the_old_failures(tmp_path_factory, plant):
    # the robust SMC as the full-state design made it (speed 1, the estimator's own rule): the
    # export refuses it now; written anyway, the bench shows what the issue measured
    from twip_codegen.control import DesignOptions, build
    from twip_codegen.firmware.export_nxtosek import export_nxtosek
    from twip_codegen.sim.sensors import SENSOR_PRESETS
    design = twip.Plant("nxtway-gs", "physics-linear")
    out = tmp_path_factory.mktemp("old") / "smc"
    export_nxtosek(design.robot, build("smc", design, DesignOptions(dt=0.004)), out, SENSOR_PRESETS["nxt"])
    old = DropIn(out, tmp_path_factory.mktemp("build"))
    assert bench(old, plant, 0.004, None, 0, 0)[0] is False           # up at the nominal period
    assert bench(old, plant, 0.005, None, 0, 0)[0] is True            # falls at 5 ms
    assert bench(old, plant, 0.0045, None, 0, 0)[0] is True           # and at 4.5 ms
    assert bench(old, plant, 0.004, 0.008, 0, 0)[0] is True           # and with 8 ms every 10th
