"""The nxtOSEK / EV3RT drop-in v2 (issue #32) and the C-injection fixes (#34, class 1).

Each behaviour is checked by two computations: the host build against the emulated NXT and EV3
builds of the same program, a C++ caller with the host's g++ and with arm-none-eabi-g++, a run
with a jump against a run without it, an edited balancer_param.c against the exported one.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

import twip_codegen as twip
from twip_codegen.control import DesignOptions, build
from twip_codegen.core.errors import InputError
from twip_codegen.firmware.c_text import c_comment, c_float
from twip_codegen.firmware.export_nxtosek import export_nxtosek
from twip_codegen.firmware.nxtosek_budget import TARGETS, budget_nxtosek, call_graph_stack
from twip_codegen.sim import sensors as S

from .conftest import require_tool

NXT = S.SENSOR_PRESETS["nxt"]
EV3 = S.SENSOR_PRESETS["ev3"]
HOSTILE = ["r3 */ int injected_by_robot_file; /*", "a\n#error injected\nb", "nul\x00byte", "tri??/\nx ??= ??( ??)",
           "#define x 1", "back\\", "*/*/ /* //", "\u00e9\r\t"]


def _drop_in(tmp_path: Path, robot="nxtway-gs", controller="smc", sensors=NXT) -> Path:
    plant = twip.Plant(robot, "physics-linear")
    ctrl = build(controller, plant, DesignOptions(surface="robust", dt=sensors.period))
    out = tmp_path / f"bal_{controller}_{sensors.name}"
    export_nxtosek(plant.robot, ctrl, out, sensors)
    return out


@pytest.fixture(scope="module")
def smc_nxt(tmp_path_factory):
    return _drop_in(tmp_path_factory.mktemp("v2"))


@pytest.fixture(scope="module")
def nxtosek_nxt(tmp_path_factory):
    return _drop_in(tmp_path_factory.mktemp("v2"), controller="nxtosek")


@pytest.fixture(scope="module")
def smc_ev3(tmp_path_factory):
    return _drop_in(tmp_path_factory.mktemp("v2"), robot="ev3way-et", sensors=EV3)


def _sources(folder: Path) -> list[str]:
    return [str(p) for p in sorted(folder.glob("*.c"))]


# ---- one escaping function, float literals in range (#34) ----

@pytest.mark.parametrize("text", HOSTILE)
def test_c_comment_leaves_nothing_that_can_end_or_leave_the_comment(text):
    out = c_comment(text)
    assert "*/" not in out and "/*" not in out and "??" not in out
    assert not any(ord(ch) < 32 or ord(ch) > 126 for ch in out)
    assert not out.endswith("\\")


def test_c_comment_compiles_to_nothing_with_trigraphs_on(tmp_path):
    cc = require_tool("cc")
    body = "".join(f"/* {c_comment(t)} */\n// {c_comment(t)}\n" for t in HOSTILE)
    (tmp_path / "x.c").write_text(body + "int kept;\n")
    subprocess.run([cc, "-std=c99", "-trigraphs", "-Wall", "-Wextra", "-Werror", "-c", str(tmp_path / "x.c"),
                    "-o", str(tmp_path / "x.o")], check=True)
    symbols = subprocess.run(["nm", str(tmp_path / "x.o")], capture_output=True, text=True, check=True).stdout
    assert "kept" in symbols and "injected" not in symbols


def test_both_exports_use_the_one_escaping_function():
    from twip_codegen.firmware import export
    from twip_codegen.firmware import export_nxtosek as nx
    assert export.comment_text is c_comment and nx.c_comment is c_comment
    source = Path(nx.__file__).read_text() + Path(export.__file__).read_text()
    assert "json.dumps(str(" not in source            # no second escaper


def test_a_hostile_robot_name_defines_nothing_in_the_nxtosek_export(tmp_path):
    cc = require_tool("cc")
    preset = Path(twip.__file__).parent / "model" / "robots" / "nxtway-gs.toml"
    hostile = 'name = "r3 */ int injected_by_robot_file; /* ??/ \\n#error x"'     # TOML: a newline
    text = re.sub(r'^name = .*$', lambda m: hostile, preset.read_text(), flags=re.M)
    robot_file = tmp_path / "r3.toml"
    robot_file.write_text(text)
    robot = twip.load_robot(str(robot_file))
    plant = twip.Plant(robot, "physics-linear")
    ctrl = build("lqr", plant, DesignOptions(dt=NXT.period))
    out = tmp_path / "bal"
    export_nxtosek(robot, ctrl, out, NXT)
    assert "injected_by_robot_file" in (out / "balancer.c").read_text()       # the name is kept, escaped
    lib = tmp_path / "lib.o"
    subprocess.run([cc, "-std=c99", "-trigraphs", "-r", "-nostdlib", "-I", str(out), *_sources(out), "-o", str(lib)],
                   check=True)
    symbols = subprocess.run(["nm", str(lib)], capture_output=True, text=True, check=True).stdout
    assert "injected_by_robot_file" not in symbols


def test_a_value_beyond_float_is_refused_naming_parameter_value_unit_and_range():
    with pytest.raises(InputError) as err:
        c_float(1.59e299, "float", "encoder_scale", "count/rad")
    msg = str(err.value)
    assert "encoder_scale" in msg and "1.59e+299" in msg and "count/rad" in msg and "3.40282e+38" in msg
    assert "\n" not in msg
    assert c_float(float("inf")) == "INFINITY" and c_float(0.1) == "0.1f" and c_float(2, "double") == "2.0"


def test_encoder_counts_1e300_exits_2_in_one_line(tmp_path):
    from .test_cli import twip_cli
    (tmp_path / "s.toml").write_text("[sensors]\nencoder_counts = 1e300\n")
    out = twip_cli("export", "--api", "nxtosek", "--sensors", str(tmp_path / "s.toml"), "--out",
                   str(tmp_path / "o"))
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "encoder_counts" in lines[0] and "1e+300" in lines[0], out.stderr
    assert "count per revolution" in lines[0] and "Traceback" not in out.stderr


# ---- the C++ caller (nxtOSEK's ecrobot++.mak, EV3RT's app.cpp) ----

CPP_CALLER = r"""
#include "balancer.h"
#include <cstdio>
int main() {
    signed char l = 0, r = 0;
    balance_init();
    K_THETADOT = K_THETADOT * 1.0F;                 /* owner-tunable from C++ */
    for (int k = 0; k < 10; ++k)
        balance_control(0.0F * CMD_MAX, 0.0F, OFFSET, OFFSET, 0.0F, 0.0F, 8000.0F, &l, &r);
    std::printf("%d %d %d %.6f %.6f\n", l, r, balance_status(), (double)DEG2RAD, (double)EXEC_PERIOD);
    return 0;
}
"""


@pytest.mark.parametrize("target", ["host", "nxt", "ev3"])
def test_a_cpp_caller_compiles_and_links(smc_nxt, tmp_path, target):
    (tmp_path / "main.cpp").write_text(CPP_CALLER)
    if target == "host":
        cc, cxx, flags, link = require_tool("gcc"), require_tool("g++"), [], ["-lm"]
    else:
        cc, cxx = require_tool("arm-none-eabi-gcc"), require_tool("arm-none-eabi-g++")
        flags, link = TARGETS[target]["flags"], ["--specs=nosys.specs", "-lm"]
    objects = []
    for src in _sources(smc_nxt):
        obj = tmp_path / (Path(src).stem + ".o")
        subprocess.run([cc, *flags, "-std=c99", "-I", str(smc_nxt), "-c", src, "-o", str(obj)], check=True)
        objects.append(str(obj))
    exe = tmp_path / "app"
    subprocess.run([cxx, *flags, "-DOFFSET=600.0F", "-I", str(smc_nxt), str(tmp_path / "main.cpp"), *objects,
                    *link, "-o", str(exe)], check=True)
    if target == "host":
        out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.split()
        assert out[2] == "0" and out[3] == "0.017453" and out[4] == "0.004000"
    nm = "nm" if target == "host" else "arm-none-eabi-nm"
    symbols = subprocess.run([nm, str(exe)], capture_output=True, text=True, check=True).stdout
    assert " balance_init" in symbols and "_Z12balance_initv" not in symbols   # C linkage


# ---- faults, as a robot needs them ----

FAULTS = r"""
#include <math.h>
#include <stdio.h>
#include "balancer.h"
static signed char l, r;
static void step(float fwd, float gyro, float offset, float el, float er, float mv) {
    balance_control(fwd, 0, gyro, offset, el, er, mv, &l, &r);
}
int main(void) {
    int k;
    balance_init();
    for (k = 0; k < 100; ++k) step(0, OFF + (k % 5) - 2, OFF, 0, 0, 8000);
    printf("ok %d %d %d\n", l, r, balance_status());
    step(0, GMAX + 50, OFF, 0, 0, 8000); printf("clip_high %d %d %d\n", l, r, balance_status());
    step(0, GMIN - 50, OFF, 0, 0, 8000); printf("clip_low %d %d %d\n", l, r, balance_status());
    step(0, OFF, OFF, 0, 0, 8000); printf("after_clip %d %d %d\n", l, r, balance_status());
    balance_init();
    step(0, OFF, NAN, 0, 0, 8000); printf("nan_offset %d %d %d\n", l, r, balance_status());
    step(0, OFF + 30, NAN, 0, 0, 8000); printf("nan_offset2 %d %d %d\n", l, r, balance_status());
    for (k = 0; k < 25; ++k) step(0, OFF + 30, OFF, 0, 0, 8000);
    printf("valid_offset %d %d %d\n", l, r, balance_status());
    step(0, OFF, OFF, 0, 0, 0); printf("battery %d %d %d\n", l, r, balance_status());
    step(0, NAN, OFF, 0, 0, 8000); printf("nan_gyro %d %d %d\n", l, r, balance_status());
    step(INFINITY, OFF, OFF, 0, 0, 8000); printf("inf_cmd %d %d %d\n", l, r, balance_status());
    step(0, INFINITY, OFF, 0, 0, 8000); printf("inf_gyro %d %d %d\n", l, r, balance_status());
    step(0, OFF, OFF, 0, 0, 8000); printf("resumed %d %d %d\n", l, r, balance_status());
    return 0;
}
"""

JUMP = r"""
#include <stdio.h>
#include "balancer.h"
int main(void) {
    signed char l = 0, r = 0;
    int k;
    balance_init();
    for (k = 0; k < 400; ++k) {
        float e = (float)(k < 200 ? k / 4 : 50 + (k > 210 ? (k - 210) / 4 : 0));  /* still around k = 205 */
        float g = OFF + (float)((k % 40) - 20) * 0.5F;
        float jump = k >= JUMP_AT ? JUMP_BY : 0.0F;
        balance_control(30, 0, g, OFF, e + jump, e + 1 + jump, 8000, &l, &r);
        printf("%d,%d,%d\n", l, r, balance_status());
    }
    return 0;
}
"""


def _host_build(folder: Path, source: str, tmp_path: Path, defines: list[str], extra: list[str] = ()) -> Path:
    """source as main.c with the folder's C, for the host, under ASan and UBSan: the executable."""
    cc = require_tool("cc")
    (tmp_path / "main.c").write_text(source)
    exe = tmp_path / f"run{abs(hash(tuple(defines + list(extra)))) % 10**8}"
    sources = [str(tmp_path / "main.c"), *[s for s in _sources(folder) if not extra or "balancer_param" not in s]]
    subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", "-fsanitize=address,undefined",
                    "-fno-sanitize-recover=all", "-I", str(folder), *defines, *sources, *extra, "-lm", "-o", str(exe)],
                   check=True)
    return exe


def _host_run(folder: Path, source: str, tmp_path: Path, defines: list[str], extra: list[str] = ()) -> str:
    exe = _host_build(folder, source, tmp_path, defines, extra)
    return subprocess.run([str(exe)], capture_output=True, text=True, check=True, timeout=120).stdout


def _rows(text: str) -> dict[str, list[int]]:
    return {line.split()[0]: [int(v) for v in line.split()[1:]] for line in text.splitlines()}


@pytest.mark.parametrize("case", ["smc_nxt", "nxtosek_nxt", "smc_ev3"])
def test_faults_are_flagged_and_control_goes_on(case, request, tmp_path):
    folder = request.getfixturevalue(case)
    s = EV3 if case.endswith("ev3") else NXT
    rows = _rows(_host_run(folder, FAULTS, tmp_path, [f"-DOFF={s.gyro_offset}F", f"-DGMAX={s.gyro_max}F",
                                                       f"-DGMIN={s.gyro_min}F"]))
    assert rows["ok"][2] == 0
    # a clipped gyro is used and flagged: PWM from the clipped reading, the next call is clean
    assert rows["clip_high"][2] == 256 and rows["clip_low"][2] == 256
    assert rows["clip_high"][:2] != [0, 0] and rows["clip_low"][:2] != [0, 0]
    assert rows["after_clip"][2] == 0
    # an invalid offset waits with PWM 0 and a clear status, and recovers once valid
    assert rows["nan_offset"] == [0, 0, 512] and rows["nan_offset2"] == [0, 0, 512]
    assert rows["valid_offset"][2] == 0 and rows["valid_offset"][:2] != [0, 0]
    assert rows["battery"] == [0, 0, 32]
    assert rows["nan_gyro"] == [0, 0, 64] and rows["inf_cmd"] == [0, 0, 64]
    assert rows["inf_gyro"] == [0, 0, 64]   # not clipped and used: an infinite reading is a fault
    assert rows["resumed"][2] == 0


COMMANDS = r"""
#include <stdio.h>
#include "balancer.h"
int main(void) {
    signed char l = 0, r = 0;
    int k;
    balance_init();
    for (k = 0; k < 300; ++k) {
        float fwd = k < 50 ? 0 : (k < 60 ? FIRST : 0), turn = k < 50 ? 0 : (k < 60 ? -FIRST : 0);
        balance_control(fwd, turn, OFF + (float)((k % 7) - 3), OFF, (float)(k / 9), (float)(k / 8), 8000, &l, &r);
        printf("%d,%d,%d\n", l, r, balance_status());
    }
    return 0;
}
"""


@pytest.mark.parametrize("case", ["smc_nxt", "nxtosek_nxt"])
def test_a_command_beyond_cmd_max_is_taken_as_cmd_max(case, request, tmp_path):
    """A finite command of 1e30 for 40 ms gives the PWM of CMD_MAX (100) call by call: it does not
    stay in the commands' low-pass (nor in nxtOSEK's) for seconds."""
    folder = request.getfixturevalue(case)
    runs = {first: _host_run(folder, COMMANDS, tmp_path, [f"-DOFF={NXT.gyro_offset}F", f"-DFIRST={first}F"])
            for first in ("1e30", "100.0", "80.0")}
    assert runs["1e30"] == runs["100.0"] != runs["80.0"]


RESET = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include "twip_f32_balance.h"
/* a balancer reset after a run (or initialised over garbage) steps as a fresh one, in one algorithm */
static twip_f32_balance_config cfg = {
    .algorithm = ALGORITHM, .dt = 0.004f, .gyro_scale = 57.29577951308232f,
    .encoder_scale = 57.29577951308232f, .wheel_radius = 0.04f, .track_width = 0.14f,
    .speed_alpha = 0.4f, .offset_wn = 0.3f, .gyro_offset = 600.0f, .gyro_min = -INFINITY,
    .gyro_max = INFINITY, .encoder_jump = INFINITY, .battery_gain = 0.001089f, .battery_offset = 0.625f,
    .battery_min = 1.0f, .pwm_max = 100.0f, .ref_gain = {{0, 0}, {12.86f, -0.90f}, {12.86f, 0.90f}},
    .nxt = {-0.870303f, -31.9978f, -1.1566f, -2.78873f, -0.44721f, 0.8f, 0.996f, 25.0f},
    .turn_gain = 2.245763097909976f, .command_alpha = 0.996f};
static void run(twip_f32_balancer *b, int n, float speed, int print) {
    int k;
    for (k = 0; k < n; ++k) {
        twip_f32_sensors s = {0};
        twip_f32_commands c = {speed, 0.5f * speed};
        twip_f32_actuators a;
        int st;
        s.gyro = 600.0f + 10.0f * sinf(k * 0.1f); s.encoder[0] = (float)(k / 5); s.encoder[1] = (float)(k / 4);
        s.battery = 8000;
        st = twip_f32_balancer_step(b, &s, &c, &a);
        if (print) printf("%d %d %d %a %a\n", a.pwm[0], a.pwm[1], st, b->x_hat[0], b->x_hat[1]);
    }
}
int main(int argc, char **argv) {
    static twip_f32_balancer b;
    twip_f32_balancer *p = &b;
    twip_f32_controller law;
    int i;
    memset(&law, 0, sizeof law);
    law.kind = TWIP_CTRL_LINEAR; law.u_max = 8.0f;
    for (i = 0; i < 6; ++i) law.law.linear.K[0][i] = law.law.linear.K[1][i] = -(float)(i + 1);
    if (argv[1][0] == 'g') { p = malloc(sizeof *p); memset(p, 0xff, sizeof *p); }   /* garbage */
    twip_f32_balancer_init_law(p, &cfg, &law, twip_f32_linear_control_ref);
    if (argv[1][0] == 'r') { run(p, 500, 0.3f, 0); twip_f32_balancer_reset(p); }  /* a run, then a reset */
    run(p, 80, 0.0f, 1);
    if (p != &b) free(p);
    (void)argc;
    return 0;
}
"""


@pytest.mark.parametrize("algorithm", ["TWIP_BAL_ESTIMATOR", "TWIP_BAL_NXTOSEK", "TWIP_BAL_NXTOSEK_ESTIMATE"])
def test_a_reset_balancer_steps_as_a_fresh_one(algorithm, smc_nxt, tmp_path):
    """The generated _balancer_reset zeroes what the next step reads before it writes it (the
    commands' filter and integral in nxtOSEK's estimate mode too), without memset: after a run and a
    reset, and over a balancer of garbage, the outputs equal a fresh balancer's bit for bit."""
    exe = _host_build(smc_nxt, RESET, tmp_path, [f"-DALGORITHM={algorithm}"])
    out = {how: subprocess.run([str(exe), how], capture_output=True, text=True, check=True, timeout=60).stdout
           for how in ("fresh", "reset", "garbage")}
    rows = [line.split() for line in out["fresh"].splitlines()]
    assert len(rows) == 80 and any(r[2] == "0" and r[:2] != ["0", "0"] for r in rows)   # it ran and acted
    assert out["reset"] == out["fresh"] and out["garbage"] == out["fresh"]


def test_ev3_readings_at_or_below_zero_are_used(smc_ev3, tmp_path):
    """EV3 code passes offset 0 and the gyro in deg/s: negative rates are ordinary readings."""
    src = FAULTS.replace('printf("ok %d %d %d\\n", l, r, balance_status());',
                         'step(0, -5, 0, 0, 0, 9000); printf("ok %d %d %d\\n", l, r, balance_status());')
    rows = _rows(_host_run(smc_ev3, src, tmp_path, ["-DOFF=0.0F", "-DGMAX=440.0F", "-DGMIN=-440.0F"]))
    assert rows["ok"][2] == 0 and rows["ok"][:2] != [0, 0]


@pytest.mark.parametrize("case", ["smc_nxt", "nxtosek_nxt"])
def test_an_encoder_jump_is_absorbed_and_flagged_once(case, request, tmp_path):
    """A counter reset while the wheels are still (nxt_motor_set_count) leaves the PWM as it was
    without it; the call of the jump flags BALANCE_ENCODER_JUMP, the next ones are clean."""
    folder = request.getfixturevalue(case)
    base = _host_run(folder, JUMP, tmp_path, ["-DOFF=600.0F", "-DJUMP_AT=100000", "-DJUMP_BY=0.0F"])
    jumped = _host_run(folder, JUMP, tmp_path, ["-DOFF=600.0F", "-DJUMP_AT=205", "-DJUMP_BY=-1.0e5F"])
    a = [[int(v) for v in line.split(",")] for line in base.splitlines()]
    b = [[int(v) for v in line.split(",")] for line in jumped.splitlines()]
    assert [row[:2] for row in a] == [row[:2] for row in b]
    assert b[205][2] == 1024 and all(row[2] == 0 for row in b[206:]) and all(row[2] == 0 for row in a)


# ---- balancer_param.c: the owner's, honoured ----

def test_balancer_param_c_is_what_the_balancer_runs(smc_nxt, nxtosek_nxt, tmp_path):
    src = JUMP
    flags = ["-DOFF=600.0F", "-DJUMP_AT=100000", "-DJUMP_BY=0.0F"]
    for folder, edit in ((smc_nxt, ("SMC_REACHING_GAIN = ", "SMC_REACHING_GAIN = 0.5f * ")),
                         (nxtosek_nxt, ("float K_I = ", "float K_I = 2.0f * ")),
                         (smc_nxt, ("float K_THETADOT = ", "float K_THETADOT = 0.0f * "))):
        base = _host_run(folder, src, tmp_path, flags)
        edited = tmp_path / f"param_{folder.name}_{edit[0][:4].strip()}.c"
        text = (folder / "balancer_param.c").read_text()
        assert edit[0] in text
        edited.write_text(text.replace(edit[0], edit[1]))
        changed = _host_run(folder, src, tmp_path, flags, [str(edited)])
        assert changed != base, edit


NXTOSEK_PARAM = """
float A_D = 0.8F; float A_R = 0.996F;
float K_F[4] = {-0.870303F, -31.9978F, -1.1566F, -2.78873F};
float K_I = -0.44721F; float K_PHIDOT = 25.0F; float K_THETADOT = 7.5F;
const float BATTERY_GAIN = 0.001089F; const float BATTERY_OFFSET = 0.625F;
"""


def test_an_nxtosek_balancer_param_c_runs_the_nxtosek_export_and_fails_loudly_with_smc(smc_nxt, nxtosek_nxt,
                                                                                        tmp_path):
    own = tmp_path / "own_param.c"
    own.write_text(NXTOSEK_PARAM)
    flags = ["-DOFF=600.0F", "-DJUMP_AT=100000", "-DJUMP_BY=0.0F"]
    assert _host_run(nxtosek_nxt, JUMP, tmp_path, flags, [str(own)]) == _host_run(nxtosek_nxt, JUMP, tmp_path, flags)
    cc = require_tool("cc")
    (tmp_path / "main.c").write_text(JUMP)
    proc = subprocess.run([cc, "-std=c99", "-I", str(smc_nxt), *flags, str(tmp_path / "main.c"),
                           *[s for s in _sources(smc_nxt) if "balancer_param" not in s], str(own), "-lm",
                           "-o", str(tmp_path / "x")], capture_output=True, text=True)
    assert proc.returncode != 0 and "undefined reference to `SMC_C'" in proc.stderr


# ---- the budget on the owners' processors ----

def test_call_graph_stack_takes_the_deepest_chain_and_resolves_the_indirect_call():
    frames = {"a": 10, "b": 20, "c": 5, "law": 40, "leaf": 1}
    calls = {"a": {"b", "c"}, "b": {"__indirect_call"}, "c": {"leaf"}}
    assert call_graph_stack(frames, calls, "a", "law") == (70, ["a", "b", "law"])
    with pytest.raises(Exception, match="recursion"):
        call_graph_stack(frames, {"a": {"b"}, "b": {"a"}}, "a")


@pytest.fixture(scope="module")
def budgets(smc_nxt, nxtosek_nxt):
    for tool in ("arm-none-eabi-gcc", "arm-none-eabi-size", "arm-none-eabi-nm", "arm-none-eabi-objdump",
                 "qemu-system-arm"):
        require_tool(tool)
    return {"smc": budget_nxtosek(smc_nxt), "nxtosek": budget_nxtosek(nxtosek_nxt)}


def test_only_the_chosen_law_is_linked(budgets, smc_nxt, tmp_path):
    for key, b in budgets["smc"].items():
        assert "twip_f32_cas_ismc_law" not in b["chain"] and b["unknown_frames"] == [], key
        assert b["only_allowed_calls"], b["undefined_symbols"]
    # the whole dispatch links every law: at least 1.5 KB more on the NXT
    dispatch = tmp_path / "dispatch"
    dispatch.mkdir()
    for p in smc_nxt.iterdir():
        text = p.read_text()
        if p.name == "balancer.c":
            text = text.replace("twip_f32_smc_control_ref)", "twip_f32_control_ref)")
        (dispatch / p.name).write_text(text)
    every = budget_nxtosek(dispatch, targets=("nxt",), instructions=False)["nxt"]
    assert every["code"]["text"] > budgets["smc"]["nxt"]["code"]["text"] + 1500


def test_the_nxt_budget(budgets):
    """The NXT (ARM7TDMI Thumb -Os): the default sliding-mode law and nxtOSEK's algorithm each within
    256 B of stack from balance_control and 6 KB of linked code, soft-float helpers included; the
    SMC's deepest chain is balance_control, its law's entry and the CasADi law (no frame between)."""
    for name in ("smc", "nxtosek"):
        nxt = budgets[name]["nxt"]
        assert nxt["stack"] <= 256 and nxt["code"]["text"] <= 6144, (name, nxt["stack"], nxt["code"])
    assert budgets["smc"]["nxt"]["chain"][:2] in (["balance_control", "twip_f32_smc_control_ref"],
                                                  ["balance_control", "twip_f32_balancer_estimate"])
    print({k: {t: (b["stack"], b["code"]["text"], b["instructions_per_call"]) for t, b in v.items()}
           for k, v in budgets.items()})


def test_every_target_prints_what_the_host_prints(budgets, smc_nxt, nxtosek_nxt, tmp_path):
    """measure.c's PWM lines: host x86-64 against the emulated ARM7TDMI, ARM926EJ-S and M4F."""
    from twip_codegen.firmware.nxtosek_budget import measure_source
    cc = require_tool("cc")
    for name, folder in (("smc", smc_nxt), ("nxtosek", nxtosek_nxt)):
        exe = tmp_path / f"host_{name}"
        subprocess.run([cc, "-std=c99", "-O2", "-ffp-contract=off", *measure_source(folder, 600.0, 1.0), "-lm",
                        "-o", str(exe)], check=True)
        host = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout.splitlines()
        assert len(host) == 40 and any(line.split(",")[1] != "0" for line in host)
        for key, b in budgets[name].items():
            assert b["rows"] == host, (name, key)
            assert b["instructions_per_call"] > 0


# ---- the EV3 ----

def test_the_ev3_sensors_and_robot_preset():
    robot = twip.load_robot("ev3way-et")
    s = S.load_sensors("robot", robot)
    assert s is EV3 and s.gyro_offset == 0 and (s.gyro_min, s.gyro_max) == (-440.0, 440.0)
    assert abs(s.gyro_scale - 180 / 3.141592653589793) < 1e-12 and s.period == 0.004
    source = (Path(twip.__file__).parent / "model" / "robots" / "ev3way-et.toml").read_text()
    assert "NO PUBLISHED PHYSICAL PARAMETER SET WAS FOUND" in source and "ESTIMATES" in source


def test_an_ev3_offset_of_0_with_the_nxt_range_says_so(smc_nxt, tmp_path):
    """The EV3's offset 0 against the NXT gyro's range (0, 1023): a clear status, not a silent 0."""
    src = FAULTS.replace('printf("ok %d %d %d\\n", l, r, balance_status());',
                         'balance_init(); step(0, -5, 0, 0, 0, 9000); '
                         'printf("ok %d %d %d\\n", l, r, balance_status());')
    rows = _rows(_host_run(smc_nxt, src, tmp_path, ["-DOFF=600.0F", "-DGMAX=1023.0F", "-DGMIN=0.0F"]))
    assert rows["ok"] == [0, 0, 512 | 256]
