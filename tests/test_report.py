"""twip simulate and twip report: outputs, recomputability, bad input."""

from __future__ import annotations

import json
import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.studies.report import write_report

from .test_cli import assert_usage_error, twip_cli

ROOT = Path(__file__).resolve().parents[1]


def strict_json(text):
    return json.loads(text, parse_constant=lambda name: pytest.fail(f"non-standard JSON {name}"))


def test_simulate_json_lets_a_reader_recompute_every_control_value():
    out = twip_cli("simulate", "--controller", "smc", "--surface", "designed",
                   "--x0", "-0.05,0.1,0.02,0,0.1,0", "--t-end", "1", "--json")
    assert out.returncode == 0, out.stderr
    data = strict_json(out.stdout)
    c = data["controller"]
    A, B, C = np.array(c["A"]), np.array(c["B"]), np.array(c["C"])
    x, u = np.array(data["x"]), np.array(data["u"])
    CB = C @ B
    for k in (0, 10, 500, 999):
        s = C @ x[k]
        switching = c["reaching_gain"] * s / (np.abs(s) + c["boundary_layer"])
        want = -np.linalg.solve(CB, C @ A @ x[k]) - np.linalg.solve(CB, switching)
        np.testing.assert_allclose(u[k], np.clip(want, -c["voltage_limit"], c["voltage_limit"]),
                                   rtol=1e-9, atol=1e-9)
    assert data["sliding"]["stable"] is True and data["fell"] is False
    assert "reaching condition holds" in data["sliding"]["reaching"]
    assert len(data["t"]) == len(data["x"]) == 1001


def test_simulate_paper_surface_reports_unstable_sliding_and_fall():
    data = strict_json(twip_cli("simulate", "--surface", "paper", "--t-end", "8", "--json").stdout)
    assert data["sliding"]["stable"] is False and data["fell"] is True
    assert data["metrics"]["angle_settling_time"] is None   # inf is not JSON: null


def test_simulate_csv(tmp_path):
    path = tmp_path / "run.csv"
    out = twip_cli("simulate", "--controller", "lqr", "--t-end", "0.5", "--csv", str(path))
    assert out.returncode == 0, out.stderr
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    assert table.shape == (501, 1 + 6 + 2 + 2)
    assert path.read_text().splitlines()[0].startswith("t,Xr,Xr_dot,theta_p")


def test_surface_file(tmp_path):
    ctrl = twip.SlidingMode.design(twip.Plant("nxtway-gs", "physics-linear"))
    path = tmp_path / "surface.toml"
    path.write_text(f"C = {ctrl.C.tolist()}\nreaching_gain = 0.2\nboundary_layer = 0.5\n")
    data = strict_json(twip_cli("simulate", "--surface", str(path), "--t-end", "1", "--json").stdout)
    np.testing.assert_allclose(data["controller"]["C"], ctrl.C)
    assert data["controller"]["reaching_gain"] == 0.2


@pytest.mark.parametrize("args, words", [
    (["simulate", "--rate", "0"], ["--rate"]),
    (["simulate", "--rate", "-1000"], ["--rate"]),
    (["simulate", "--t-end", "0"], ["--t-end"]),
    (["simulate", "--x0", "0,0,0"], ["--x0", "6"]),
    (["simulate", "--x0", "0,0,nan,0,0,0"], ["--x0", "finite"]),
    (["simulate", "--robot", "nope"], ["nope"]),
    (["simulate", "--surface", "missing.toml"], ["surface"]),
    (["report", "--out", "x", "--rate", "0"], ["--rate"]),
])
def test_bad_input_exits_2(args, words):
    assert_usage_error(args, words)


def test_bad_surface_shape_exits_2(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("C = [[1, 2, 3]]\n")
    assert_usage_error(["simulate", "--surface", str(path)], ["2x6"])


NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?:\s?%)?")


def _json_numbers(value, out):
    if isinstance(value, bool) or value is None:
        return out
    if isinstance(value, (int, float)):
        out.append(abs(float(value)))
    elif isinstance(value, dict):
        for v in value.values():
            _json_numbers(v, out)
    elif isinstance(value, list):
        for v in value:
            _json_numbers(v, out)
    return out


def _md_numbers(md):
    """(value, half a unit of its last printed digit) for every number the report prints above
    the errata (figure links and the errata's formulas are not results)."""
    body = md.split("## Errata")[0]
    out = []
    for line in body.splitlines():
        if line.startswith("!["):
            continue
        for token in NUMBER.findall(line):
            percent = token.endswith("%")
            text = token.rstrip("%").strip()
            mantissa = text.lower().split("e")[0]
            decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
            exponent = int(text.lower().split("e")[1]) if "e" in text.lower() else 0
            value, tol = abs(float(text)), 0.5 * 10.0 ** (exponent - decimals)
            if percent:
                value, tol = value / 100, tol / 100
            out.append((token, value, tol * (1 + 1e-9)))
    return out


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    data = write_report(twip.load_robot("nxtway-gs"), out, t_end=12.0, box_samples=20)
    return out, data


def test_report_refuses_a_user_folder_but_replaces_an_earlier_report_and_forces(report, tmp_path, monkeypatch,
                                                                             capsys):
    # write_report writes exactly report_files() (the real CLI run of report into a new folder is
    # tests/test_install.py's, from the installed package).  The folder rules are the CLI's and
    # files.atomic_folder's, not the report's computation: three CLI runs write the module's report
    # files again through the same atomic folder (its writer replaced) into a new folder, over an
    # earlier report, and with --force into a folder of the user's.
    from twip_codegen import cli
    from twip_codegen.core.files import atomic_folder
    from twip_codegen.studies import report as report_module
    out, _ = report
    assert sorted(p.name for p in out.iterdir()) == sorted(report_module.report_files())
    made = {p.name: p.read_bytes() for p in out.iterdir()}

    def same_report(robot, out, *args, **kwargs):
        with atomic_folder(Path(out)) as tmp:
            for name, content in made.items():
                (tmp / name).write_bytes(content)
        return json.loads(made["report.json"])
    monkeypatch.setattr(report_module, "write_report", same_report)
    monkeypatch.chdir(tmp_path)
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "notes.txt").write_text("someone's own file\n")
    fast = ["--t-end", "0.1", "--rate", "100"]
    assert cli.main(["report", *fast, "--out", "new"]) == 0, capsys.readouterr()
    assert sorted(p.name for p in (tmp_path / "new").iterdir()) == sorted(made)
    (tmp_path / "new" / "report.md").write_text("stale\n")
    assert cli.main(["report", *fast, "--out", "new"]) == 0, capsys.readouterr()   # an earlier report: replaced
    assert (tmp_path / "new" / "report.md").read_bytes() == made["report.md"]
    assert cli.main(["report", *fast, "--out", "user"]) == 2                # a folder of the user's: refused
    assert "--force" in capsys.readouterr().err
    assert cli.main(["report", *fast, "--out", "user", "--force"]) == 0, capsys.readouterr()
    assert (tmp_path / "user" / "notes.txt").read_text() == "someone's own file\n"
    assert (tmp_path / "user" / "report.md").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]     # no temporaries left


def test_report_writes_table_figures_and_errata(report):
    tmp_path, data = report
    md = (tmp_path / "report.md").read_text()
    assert "## Table II" in md and "| position |" in md and "Errata" in md
    for name in ("position", "speed", "angle", "voltage", "sigma", "robustness"):
        png = (tmp_path / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = struct.unpack(">II", png[16:24])
        assert width > 500 and height > 300
    strict_json((tmp_path / "report.json").read_text())
    phys = data["results"]["physics"]
    assert phys["uncontrolled"]["metrics"]["fell"] and phys["smc-paper"]["metrics"]["fell"]
    assert not phys["smc-designed"]["metrics"]["fell"] and not phys["lqr"]["metrics"]["fell"]
    assert not phys["smc-robust"]["metrics"]["fell"]
    # The angle row of Table II shows the designed SMC's and LQR's computed settling times.
    angle_row = next(line for line in md.splitlines() if line.startswith("| angle |"))
    for name in ("smc-designed", "lqr"):
        value = phys[name]["metrics"]["angle_settling_time"]
        assert 0 < value < 12 and f" {value:.2f} " in angle_row, (name, value, angle_row)
    assert not any(p.name.startswith("tmp") for p in tmp_path.iterdir())


def test_every_number_in_report_md_is_one_of_report_json(report):
    tmp_path, _ = report
    data = json.loads((tmp_path / "report.json").read_text())
    numbers = np.array(sorted(_json_numbers(data, [])))
    md_numbers = _md_numbers((tmp_path / "report.md").read_text())
    assert len(md_numbers) > 150
    missing = [token for token, value, tol in md_numbers if not np.any(np.abs(numbers - value) <= tol)]
    assert not missing, missing


def test_the_verdict_is_computed_from_the_run(report):
    tmp_path, data = report
    md = (tmp_path / "report.md").read_text()
    for line in data["comparison"]["verdict"]:
        assert f"- {line}" in md
    # The Table II sentence names the row (of those that may win) whose slowest settling time is
    # the smallest, and every row within the stated 0.05 s of it as a tie (issue 33's review).
    phys = data["results"]["physics"]
    may = set(data["comparison"]["eligible"])
    slowest = {n: max(r["metrics"][f"{q}_settling_time"] for q in ("position", "speed", "angle"))
               for n, r in phys.items() if not r["metrics"]["fell"] and n in may}
    best = min(slowest, key=slowest.get)
    tied = [n for n in slowest if n != best and slowest[n] - slowest[best] < 0.05]
    first = data["comparison"]["verdict"][0].split(": ", 1)[1]
    if tied:
        assert first.startswith(f"{best}, ") and "a tie within 0.05 s" in first.split(";")[0]
        assert all(f"{n} {slowest[n]:.2f} s" in first.split(";")[0] for n in tied)
    else:
        assert first.startswith(f"{best} settles")
    assert f"{slowest[best]:.2f} s" in data["comparison"]["verdict"][0]


def test_driving_table_is_a_direct_simulation_of_the_same_schedule(report):
    # The report's figure-eight row for two controllers, against simulate() of the same schedule
    # with the tracking errors computed here from the trajectories.
    from twip_codegen.sim.driving import DRIVE_MODEL, figure_eight, path_xy
    from twip_codegen.studies.report import controllers_for
    tmp_path, data = report
    drive = data["driving"]
    assert drive["model"] == DRIVE_MODEL and {"drive_path.png", "drive_lean.png", "drive_voltage.png"} <= {
        p.name for p in tmp_path.iterdir()}
    robot = twip.load_robot("nxtway-gs")
    ctrls = controllers_for(twip.Plant(robot, "physics-linear"), "robust", 1e-3)
    s = figure_eight()
    np.testing.assert_allclose(drive["schedule"]["t"], s.t)
    t = np.arange(round(s.t[-1] / 1e-3) + 1) * 1e-3
    for name in ("smc-robust", "lqr"):
        res = twip.simulate(twip.Plant(robot, DRIVE_MODEL), ctrls[name], np.zeros(6), t_end=t[-1],
                            v_ref=s.at("v", t), yaw_rate_ref=s.at("w", t))
        late = res.t >= drive["tracking_after"]
        row = drive["controllers"][name]
        assert not res.fell and not row["fell"]
        assert row["speed_error_rms"] == pytest.approx(np.sqrt(np.mean((res.x[late, 1] - s.at("v", t)[late]) ** 2)),
                                                       rel=1e-6)
        assert row["yaw_rate_error_max"] == pytest.approx(np.max(np.abs(res.x[late, 5] - s.at("w", t)[late])),
                                                          rel=1e-6)
        assert row["peak_lean"] == pytest.approx(np.max(np.abs(res.x[:, 2])), rel=1e-9)
        assert row["peak_voltage"] == pytest.approx(np.max(np.abs(res.u)), rel=1e-9)
        # It drove the figure-eight: back near the crossing, and as far out as the circles.
        xy = path_xy(res.t, res.x)
        assert np.ptp(xy[:, 1]) == pytest.approx(4 * 0.3, rel=0.1)
    # The turn-rate limit: tracked (up, |delta_dot - w| <= 5 % of w over 4-7 s) at tracked_up_to,
    # not at fails_at; checked here on fresh runs, not by driving.turn_tracked.
    lim = drive["turn_rate_limit"]["lqr"]
    assert lim["fails_at"] is not None and 0 < lim["tracked_up_to"] < lim["fails_at"]
    t = np.arange(7001) * 1e-3
    for w, tracked in ((lim["tracked_up_to"], True), (lim["fails_at"], False)):
        res = twip.simulate(twip.Plant(robot, DRIVE_MODEL), ctrls["lqr"], np.zeros(6), t_end=7.0,
                            v_ref=0.3 * np.clip(t / 2, 0, 1), yaw_rate_ref=w * np.clip(t - 2, 0, 1))
        late = t >= 4.0
        ok = not res.fell and np.max(np.abs(res.x[late, 5] - w)) <= 0.05 * w
        assert ok == tracked, (w, tracked)
    assert "## Driving" in (tmp_path / "report.md").read_text()


def test_report_shows_the_margins_the_companion_table_and_each_columns_numbers(report):
    from twip_codegen.studies.comparison import criteria
    from twip_codegen.studies.fronts_verdict import family_tally
    from twip_codegen.studies.margins import MARGINS, margins
    tmp_path, data = report
    md = (tmp_path / "report.md").read_text()
    assert "## Disturbance margins" in md and "| step_offset_V (V) |" in md
    assert "| controller | slowest settling (s) | peak abs theta_p (rad) | peak abs u (V) | effort (V^2 s) " in md
    assert (tmp_path / "margins.png").read_bytes()[:4] == b"\x89PNG"
    # The report's margins are those of `twip margins` (an independent run of the same search).
    direct = margins("nxtway-gs", "lqr")["margins"]
    back = margins("nxtway-gs", "lqr", sign=-1)["margins"]
    for key in MARGINS:
        assert data["comparison"]["margins"]["lqr"]["margins_forward"][key] == pytest.approx(direct[key], rel=1e-12)
        assert data["comparison"]["margins"]["lqr"]["margins"][key] == pytest.approx(min(direct[key], back[key]),
                                                                                      rel=1e-12)
    # Every sliding-mode row with a boundary layer states its outside-layer fraction; the robust
    # design's certificate check is in the JSON and the text.
    for name in ("smc-robust", "smc-designed", "ismc"):
        frac = data["tuning"][name]["outside_layer_fraction"]
        assert 0 <= frac <= 1 and f"in {frac:.2%} of Table II's samples" in md
    check = data["tuning"]["smc-robust"]["check"]
    assert check["stayed_up"] == check["runs"] == 1200 and "fresh robots" in md
    assert "K = [" in md and "rule: discrete LQR" in md
    # The verdict's last sentence is the tally of the families, recomputed here from the criteria,
    # the gate (rows stable by their eigenvalues and certified at the sensor level) and the fronts.
    nominal = {n: r["metrics"] for n, r in data["results"]["physics"].items()}
    c = data["comparison"]
    certs = data["sensor_level"]["certificates"]
    eligible = {n for n, s in c["stability"].items() if s["stable"] and certs[n]["certified"]}
    assert set(c["eligible"]) == eligible and "smc-paper" not in eligible
    result = family_tally(criteria(nominal, c["scenarios"], c["box"], c["rates"], c["margins"]), eligible,
                          c["front_verdict"])
    last = c["verdict"][-1]
    for name, families in result["tally"].items():
        assert f"{name} {len(families)} ({', '.join(families)})" in last
        assert name in eligible
    # Every margin of the table is the smaller of both directions, both kept.
    for m in c["margins"].values():
        for key in MARGINS:
            assert m["margins"][key] == min(m["margins_forward"][key], m["margins_backward"][key])


def _readme_report():
    import importlib.util
    spec = importlib.util.spec_from_file_location("readme_report", ROOT / "tools" / "readme_report.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_make_demo_writes_the_readmes_blocks_from_the_report(report, tmp_path):
    tool = _readme_report()
    out, _ = report
    text = (out / "report.md").read_text()
    parts = {"comparison": ("## Table II", "## Disturbance margins", "## Verdict"),
             "driving": ("## Driving",), "sensors": ("## Sensor level",)}
    assert set(parts) == set(tool.BLOCKS)
    blocks = {name: tool.render(text, name) for name in tool.BLOCKS}
    for name, block in blocks.items():
        assert block.startswith(tool.begin(name)) and block.endswith(tool.end(name))
        for part in parts[name]:                                            # as the report wrote it
            body = text.split(part, 1)[1].split("\n## ", 1)[0]
            rows = [line for line in body.splitlines() if line.startswith("| ") or line.startswith("- ")]
            assert rows and all(row in block for row in rows), (name, part)
    readme = tmp_path / "README.md"
    stale = "".join(f"text {name}\n{tool.begin(name)}\nstale\n{tool.end(name)}\n" for name in tool.BLOCKS)
    readme.write_text(stale + "after\n")
    assert tool.main([str(out / "report.md"), str(readme)]) == 0
    assert readme.read_text() == "".join(f"text {n}\n{b}\n" for n, b in blocks.items()) + "after\n"
    readme.write_text(stale.replace(tool.end("sensors"), ""))              # a pair of markers missing
    assert tool.main([str(out / "report.md"), str(readme)]) == 2
    assert readme.read_text() == stale.replace(tool.end("sensors"), "")    # nothing written


def test_the_readmes_report_blocks_have_the_reports_layout():
    tool = _readme_report()
    text = "".join((ROOT / page).read_text() for page in sorted(set(tool.PAGES.values())))  # the docs pages
    headers = {"comparison": 3, "driving": 1, "sensors": 4}                 # tables in each block
    for name, n in headers.items():
        block = text[text.index(tool.begin(name)):text.index(tool.end(name))]
        assert sum(line.startswith("| controller |") or line.startswith("| settling time")
                   for line in block.splitlines()) == n, name


@pytest.mark.parametrize("robot", ["nxtway-gs", "caltech-segway"])
def test_voltage_and_sigma_figures_draw_only_their_window_and_show_the_same(tmp_path, monkeypatch, robot):
    """The voltage and sigma figures draw the samples up to just past their 5 s window
    (report_figures._shown) and scale y to the whole run: the same pixels as drawing every sample."""
    from PIL import Image

    from twip_codegen.studies import report, report_figures
    comparison = report.run_comparison(twip.load_robot(robot), t_end=8.0)
    u_max = twip.load_robot(robot).voltage_limit
    (tmp_path / "window").mkdir()
    (tmp_path / "all").mkdir()
    report_figures._comparison_figures(comparison, tmp_path / "window", u_max)
    monkeypatch.setattr(report_figures, "_shown", lambda t: len(t))
    report_figures._comparison_figures(comparison, tmp_path / "all", u_max)
    for name in ("voltage.png", "sigma.png"):
        with Image.open(tmp_path / "window" / name) as a, Image.open(tmp_path / "all" / name) as b:
            assert a.size == b.size
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_the_comparison_batch_gives_each_controller_its_single_run_bit_for_bit():
    """run_comparison simulates every controller in one batch per plant: each trajectory is the
    single simulate call's, bit for bit (x, u, sigma, the fall), on both plants."""
    from twip_codegen.studies import report
    robot = twip.load_robot("nxtway-gs")
    x0 = np.array([0.0, 0.1, 0.05, 0.0, 0.0, 0.0])
    comparison = report.run_comparison(robot, x0, t_end=3.0)
    for model, runs in comparison.items():
        plant = twip.Plant(robot, model)
        for name, run in runs.items():
            single = twip.simulate(plant, run["controller"], x0, t_end=3.0, dt=1e-3)
            res = run["result"]
            for key in ("x", "u", "sigma"):
                np.testing.assert_array_equal(getattr(res, key), getattr(single, key), err_msg=f"{model} {name} {key}")
            assert (res.fell, res.fall_time, res.status) == (single.fell, single.fall_time, single.status)
            assert res.integration_unstable == single.integration_unstable


def test_report_json_has_each_laws_front_and_the_verdict_reads_it(report):
    # comparison.fronts[law]: a list of points with the knob, its value, the peak voltage and the
    # settling time; the verdict at each common voltage is recomputed here from the points.
    from twip_codegen.studies.fronts_verdict import front_at, winners
    tmp_path, data = report
    c = data["comparison"]
    assert {"lqr", "lqi", "smc-robust", "nxtosek"} <= set(c["fronts"])
    for points in c["fronts"].values():
        assert points and all({"knob", "value", "max_voltage", "settling_time", "box_up", "push_margin_N",
                               "pwm_rms", "certified", "reason"} <= set(p) for p in points)
        assert all(p["certified"] is False or p["stable"] for p in points)   # no unstable point is certified
    fv = c["front_verdict"]
    tol = fv["tolerances"]["front_settling"]["tolerance"]
    for level, values in fv["at_voltage"].items():
        again = {r: front_at(pts, float(level)) for r, pts in c["fronts"].items()}
        assert again == pytest.approx(values)
        contenders = [r for r, v in again.items() if v is not None and math.isfinite(v)]
        want = winners(again, False, tol) if len(contenders) > 1 else []      # one contender: no contest
        assert fv["winners"][f"front_settling@V{level}"] == want
        assert (f"front_settling@V{level}" in fv["no_contest"]) == (len(contenders) == 1)
    md = (tmp_path / "report.md").read_text()
    assert "## Each law over its own tuning (fronts)" in md and "![fronts.png](fronts.png)" in md
    assert (tmp_path / "fronts.png").read_bytes()[:4] == b"\x89PNG"
