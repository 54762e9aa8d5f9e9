"""The drop-in's logging hook (issue #36): ``balancer_log.h`` / ``.c`` in the folder of ``twip export
--api nxtosek``, compiled the firmware tests' way (the host's cc, and arm-none-eabi-gcc run under QEMU).

Two computations each: the rows the C formats against the inputs the program was given and the PWM
the toolkit's double-precision balancer computed for them (``twip simulate --log-out``); the host's
output against the emulated NXT's, byte for byte; a full ring against the count of rows it lost.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.control.nxtosek import NxtOsek
from twip_codegen.firmware.export_nxtosek import LOG_FILES, export_nxtosek
from twip_codegen.identify.log import LOG_COLUMNS, LogError, log_from_run, read_log
from twip_codegen.sim.sensors import SENSOR_PRESETS, simulate_sensors

from .conftest import require_tool

NXT = SENSOR_PRESETS["nxt"]
PWM_MATCH = 0.98          # float balancer against the double one: a PWM per cent apart on rare rows

MAIN = r"""
#include <stdio.h>
#include "balancer.h"
#include "balancer_log.h"
#include "rows.h"
#ifdef SEMIHOST
extern void initialise_monitor_handles(void);
#endif
static void drain(void) {
    balancer_log_row row;
    char line[BALANCER_LOG_LINE];
    while (balancer_log_pop(&row)) {
        balancer_log_format(&row, line);
        fputs(line, stdout);
    }
}
int main(void) {
    int k;
    signed char l = 0, r = 0;
#ifdef SEMIHOST
    initialise_monitor_handles();
#endif
    balance_init();
    balancer_log_reset();
    fputs(balancer_log_header(), stdout);
    for (k = 0; k < N_ROWS; ++k) {
        balance_control(IN[k][0], IN[k][1], IN[k][2], IN[k][3], IN[k][4], IN[k][5], IN[k][6], &l, &r);
        balancer_log_record(IN[k][0], IN[k][1], IN[k][2], IN[k][3], IN[k][4], IN[k][5], IN[k][6], l, r);
        if (k % DRAIN_EVERY == DRAIN_EVERY - 1) drain();
    }
    drain();
    printf("# lost %lu\n", balancer_log_lost());
    return 0;
}
"""


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    folder = tmp_path_factory.mktemp("droplog")
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = NxtOsek(design, NXT.period)
    out = folder / "dropin"
    info = export_nxtosek(design.robot, ctrl, out, NXT)
    assert set(LOG_FILES) <= set(info["files"]) and all((out / f).is_file() for f in LOG_FILES)
    plant = twip.Plant("nxtway-gs")
    t = np.arange(501) * NXT.period
    v = np.where(t > 0.5, 0.2, 0.0)
    run = simulate_sensors(plant, ctrl, np.zeros(6), NXT, t_end=2.0, seed=5, v_ref=v, yaw_rate_ref=0.3)
    data = log_from_run(run, plant, design, 5, v, 0.3)
    rows = np.column_stack([data[c] for c in ("cmd_forward", "cmd_turn", "gyro", "gyro_offset", "count_l",
                                              "count_r", "battery_mv")])
    text = "\n".join("{" + ", ".join(f"{float(x):.9e}F" for x in row) + "}," for row in rows)
    (folder / "rows.h").write_text(f"#define N_ROWS {len(rows)}\nstatic const float IN[N_ROWS][7] = {{\n{text}\n}};\n")
    (folder / "main.c").write_text(MAIN)
    return folder, out, data


def _host(folder: Path, dropin: Path, defines: list[str]) -> str:
    cc = require_tool("cc")
    exe = folder / f"host{abs(hash(tuple(defines))) % 10**6}"
    sources = [str(folder / "main.c"), *map(str, sorted(dropin.glob("*.c")))]
    subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", "-fsanitize=address,undefined",
                    "-fno-sanitize-recover=all", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter",
                    "-I", str(dropin), "-I", str(folder), *defines, *sources, "-lm", "-o", str(exe)], check=True)
    return subprocess.run([str(exe)], capture_output=True, text=True, check=True, timeout=120).stdout


def test_the_hook_writes_the_rows_twip_identify_reads(setup, tmp_path):
    folder, dropin, data = setup
    text = _host(folder, dropin, ["-DDRAIN_EVERY=10"])
    assert text.splitlines()[0] == ",".join(LOG_COLUMNS) and text.rstrip().endswith("# lost 0")
    path = tmp_path / "brick.csv"
    path.write_text(text)
    log = read_log(path)
    assert log.n == len(data["t"])
    np.testing.assert_allclose(log["t"], data["t"], atol=5e-7)
    for key in ("cmd_forward", "cmd_turn", "gyro", "gyro_offset", "count_l", "count_r", "battery_mv"):
        np.testing.assert_allclose(log[key], data[key], atol=1e-4 * (1 + np.abs(data[key]).max()), err_msg=key)
    agree = (np.abs(log["pwm_l"] - data["pwm_l"]) <= 1) & (np.abs(log["pwm_r"] - data["pwm_r"]) <= 1)
    assert agree.mean() >= PWM_MATCH and np.abs(log["pwm_l"]).max() > 5


def test_a_full_ring_counts_its_lost_rows_and_the_log_shows_the_gap(setup, tmp_path):
    folder, dropin, data = setup
    text = _host(folder, dropin, ["-DDRAIN_EVERY=20", "-DBALANCER_LOG_ROWS=8"])
    lost = int(text.rstrip().splitlines()[-1].split()[-1])
    n = len(data["t"])
    kept = len(text.splitlines()) - 2
    assert lost > 0 and kept + lost == n
    path = tmp_path / "lossy.csv"
    path.write_text(text)
    with pytest.raises(LogError, match="a gap of"):
        read_log(path)


def test_the_emulated_nxt_prints_what_the_host_prints(setup):
    from twip_codegen.firmware.nxtosek_budget import TARGETS, _qemu
    folder, dropin, _ = setup
    gcc = require_tool("arm-none-eabi-gcc")
    require_tool("qemu-system-arm")
    target = TARGETS["nxt"]
    elf = folder / "nxt.elf"
    subprocess.run([gcc, *target["flags"], "-std=c99", "-ffp-contract=off", "-DSEMIHOST", "-DDRAIN_EVERY=10",
                    "-I", str(dropin), "-I", str(folder), str(folder / "main.c"), *map(str, sorted(dropin.glob("*.c"))),
                    "--specs=rdimon.specs", "-Wl,--gc-sections", "-lm", "-o", str(elf)], check=True)
    emulated = _qemu(target, elf, folder)
    assert emulated == _host(folder, dropin, ["-DDRAIN_EVERY=10"])
