"""docs/firmware-owners.md, checked: every ``$ twip`` command is run, the Makefile lines list the
files the export writes, and the C and C++ listings marked ``<!-- compiled: NAME -->`` are
compiled and linked with the export for the NXT's ARM7TDMI (nxtOSEK, C and C++) and the EV3's
ARM926EJ-S (EV3RT, C++), against stand-ins for nxtOSEK's and EV3RT's headers (the real ones need
their SDKs; the stand-ins declare the same functions with the same types)."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
from pathlib import Path

import pytest

from twip_codegen.firmware.nxtosek_budget import TARGETS

from .conftest import require_tool

DOC = Path(__file__).resolve().parent.parent / "docs" / "firmware-owners.md"

NXTOSEK_STUBS = {
    "kernel.h": "#define TASK(name) void name(void)\nstatic inline int TerminateTask(void) { return 0; }\n",
    "kernel_id.h": "/* nxtOSEK's generated task ids */\n",
    "ecrobot_interface.h": """
#ifdef __cplusplus
extern "C" {
#endif
typedef unsigned char U8; typedef unsigned short U16; typedef unsigned int U32; typedef int S32;
enum { NXT_PORT_A, NXT_PORT_B, NXT_PORT_C };
enum { NXT_PORT_S1, NXT_PORT_S2, NXT_PORT_S3, NXT_PORT_S4 };
U16 ecrobot_get_gyro_sensor(U8 port_id);
U16 ecrobot_get_battery_voltage(void);
void systick_wait_ms(U32 ms);
void nxt_motor_set_count(U32 n, S32 count);
S32 nxt_motor_get_count(U32 n);
void nxt_motor_set_speed(U32 n, int speed_percent, int brake);
#ifdef __cplusplus
}
#endif
""",
    "stubs.c": """
#include "ecrobot_interface.h"
U16 ecrobot_get_gyro_sensor(U8 p) { (void)p; return 600; }
U16 ecrobot_get_battery_voltage(void) { return 8000; }
void systick_wait_ms(U32 ms) { (void)ms; }
void nxt_motor_set_count(U32 n, S32 c) { (void)n; (void)c; }
S32 nxt_motor_get_count(U32 n) { (void)n; return 0; }
void nxt_motor_set_speed(U32 n, int s, int b) { (void)n; (void)s; (void)b; }
void calibrate_gyro_offset(void);
void TaskBalance(void);
int main(void) { calibrate_gyro_offset(); TaskBalance(); return 0; }
""",
}

EV3RT_STUBS = {
    "ev3api.h": """
#include <stdint.h>
#ifdef __cplusplus
extern "C" {
#endif
typedef int ER;
typedef enum { EV3_PORT_1, EV3_PORT_2, EV3_PORT_3, EV3_PORT_4 } sensor_port_t;
typedef enum { EV3_PORT_A, EV3_PORT_B, EV3_PORT_C, EV3_PORT_D } motor_port_t;
ER ev3_gyro_sensor_reset(sensor_port_t port);
int16_t ev3_gyro_sensor_get_rate(sensor_port_t port);
ER ev3_motor_reset_counts(motor_port_t port);
int32_t ev3_motor_get_counts(motor_port_t port);
int ev3_battery_voltage_mV(void);
ER ev3_motor_set_power(motor_port_t port, int power);
ER ext_tsk(void);
#ifdef __cplusplus
}
#endif
""",
    "app.h": """
#include <stdint.h>
#ifdef __cplusplus
extern "C" {
#endif
void balance_start(void);
void balance_task(intptr_t exinf);
#ifdef __cplusplus
}
#endif
""",
    "stubs.c": """
#include "ev3api.h"
#include "app.h"
ER ev3_gyro_sensor_reset(sensor_port_t p) { (void)p; return 0; }
int16_t ev3_gyro_sensor_get_rate(sensor_port_t p) { (void)p; return -3; }
ER ev3_motor_reset_counts(motor_port_t p) { (void)p; return 0; }
int32_t ev3_motor_get_counts(motor_port_t p) { (void)p; return 0; }
int ev3_battery_voltage_mV(void) { return 9000; }
ER ev3_motor_set_power(motor_port_t p, int w) { (void)p; (void)w; return 0; }
ER ext_tsk(void) { return 0; }
int main(void) { balance_start(); balance_task(0); return 0; }
""",
}


def _text() -> str:
    return DOC.read_text()


def _commands() -> list[list[str]]:
    return [shlex.split(line[2:]) for line in _text().splitlines() if line.startswith("$ twip ")]


def _listing(name: str) -> str:
    m = re.search(rf"<!-- compiled: {re.escape(name)} -->\n```\w*\n(.*?)```", _text(), re.S)
    assert m, name
    return m.group(1)


def _block_after(marker: str) -> str:
    """The first fenced block after the line containing ``marker``."""
    text = _text()
    start = text.index(marker)
    m = re.search(r"```\w*\n(.*?)```", text[start:], re.S)
    return m.group(1)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Every ``$ twip`` command of the page, run with its --out in a temporary folder."""
    from .test_cli import twip_cli
    root = tmp_path_factory.mktemp("docs")
    folders, outputs = {}, {}
    for args in _commands():
        assert args[0] == "twip"
        out = args[args.index("--out") + 1]
        args = [*args[1:]]
        args[args.index("--out") + 1] = str(root / out)
        run = twip_cli(*args)
        assert run.returncode == 0, (args, run.stderr)
        folders[out], outputs[out] = root / out, run.stdout
    return folders, outputs


def test_the_page_names_the_commands_it_documents():
    names = {args[args.index("--out") + 1] for args in _commands()}
    assert {"balancer_nxt", "balancer_ev3", "balancer_published", "balancer_lqr"} <= names


def test_every_command_writes_its_folder(exported):
    folders, outputs = exported
    for name, folder in folders.items():
        assert (folder / "balancer_param.c").exists() and (folder / "balancer.h").exists(), name
    report = outputs["balancer_lqr"]
    budget = json.loads(report.splitlines()[-1])
    assert set(budget) == {"nxt", "ev3", "m4f"}
    # the .oil file's STACKSIZE of 512 B holds balance_control's worst case on the NXT
    assert budget["nxt"]["stack"] < 512 - 128


def test_the_makefile_lines_list_the_files_the_export_writes(exported):
    folders, _ = exported
    nxt = {Path(p).name for p in re.findall(r"balancer_nxt/(\S+\.c)", _block_after("For a C project"))}
    assert nxt == {p.name for p in folders["balancer_nxt"].glob("*.c")}
    ev3 = set(re.findall(r"(\w+)\.o", _block_after("`Makefile.inc`")))
    assert ev3 - {"app"} == {p.stem for p in folders["balancer_ev3"].glob("*.c")}


def _objects(cc: str, flags: list[str], sources: list[Path], include: list[Path], out: Path) -> list[str]:
    objects = []
    for src in sources:
        obj = out / (src.stem + ".o")
        subprocess.run([cc, *flags, *[f"-I{p}" for p in include], "-c", str(src), "-o", str(obj)], check=True)
        objects.append(str(obj))
    return objects


@pytest.mark.parametrize("language", ["c", "c++"])
def test_the_nxtosek_task_compiles_and_links_for_the_arm7tdmi(exported, tmp_path, language):
    folders, _ = exported
    gcc, gxx = require_tool("arm-none-eabi-gcc"), require_tool("arm-none-eabi-g++")
    flags = TARGETS["nxt"]["flags"]
    for name, text in NXTOSEK_STUBS.items():
        (tmp_path / name).write_text(text)
    app = tmp_path / ("app.c" if language == "c" else "app.cpp")
    listing = _listing("nxt_app.c")
    # from C++ the task goes inside extern "C", as the page says (nxtOSEK's C++ samples do)
    app.write_text(listing if language == "c" else 'extern "C" {\n' + listing + "}\n")
    folder = folders["balancer_nxt"]
    objects = _objects(gcc, [*flags, "-std=c99"], sorted(folder.glob("*.c")) + [tmp_path / "stubs.c"],
                       [folder, tmp_path], tmp_path)
    compiler = gcc if language == "c" else gxx
    std = "-std=c99" if language == "c" else "-std=c++11"
    objects += _objects(compiler, [*flags, std, "-Wall", "-Wextra", "-Werror"], [app], [folder, tmp_path], tmp_path)
    subprocess.run([gxx, *flags, *objects, "--specs=nosys.specs", "-lm", "-o", str(tmp_path / "app.elf")], check=True)


def test_the_ev3rt_task_compiles_and_links_from_cpp_for_the_arm926ejs(exported, tmp_path):
    folders, _ = exported
    gcc, gxx = require_tool("arm-none-eabi-gcc"), require_tool("arm-none-eabi-g++")
    flags = TARGETS["ev3"]["flags"]
    for name, text in EV3RT_STUBS.items():
        (tmp_path / name).write_text(text)
    (tmp_path / "app.cpp").write_text(_listing("ev3_app.cpp"))
    folder = folders["balancer_ev3"]
    objects = _objects(gcc, [*flags, "-std=c99"], sorted(folder.glob("*.c")) + [tmp_path / "stubs.c"],
                       [folder, tmp_path], tmp_path)
    objects += _objects(gxx, [*flags, "-std=c++11", "-Wall", "-Wextra", "-Werror"], [tmp_path / "app.cpp"],
                        [folder, tmp_path], tmp_path)
    subprocess.run([gxx, *flags, *objects, "--specs=nosys.specs", "-lm", "-o", str(tmp_path / "app.elf")], check=True)
    text = (folder / "balancer.h").read_text()
    assert "0.004" in re.search(r"#define EXEC_PERIOD (\S+)", text).group(1)
