"""twip design and --surface robust / FILE across the commands."""

from __future__ import annotations

import json

import numpy as np

import twip_codegen as twip

from .test_cli import assert_usage_error, twip_cli


def test_design_out_file_reproduces_the_robust_law(tmp_path):
    path = tmp_path / "robust.toml"
    out = twip_cli("design", "--robot", "nxtway-gs", "--spread", "0.2", "--rate", "1000",
                   "--json", "--out", str(path))
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    for key in ("poles", "reaching_gain", "boundary_layer", "gain_range", "mismatch_bound",
                "sampled_sliding_poles_s", "voltage_needed", "margin", "equivalent_control"):
        assert key in report
    assert report["reaching_gain"] >= report["margin"] * report["mismatch_bound"]
    from_file = json.loads(twip_cli("simulate", "--surface", str(path), "--t-end", "2", "--json").stdout)
    on_spot = json.loads(twip_cli("simulate", "--surface", "robust", "--t-end", "2", "--json").stdout)
    np.testing.assert_allclose(from_file["u"], on_spot["u"], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(from_file["controller"]["C"], report["C"])
    assert from_file["controller"]["reaching_gain"] == report["reaching_gain"]


def test_surface_file_keys_and_rate_are_checked(tmp_path):
    ctrl = twip.SlidingMode.robust(twip.Plant("nxtway-gs", "physics-linear"))
    from twip_codegen.control.surface_file import write_surface
    good = tmp_path / "s.toml"
    write_surface(good, ctrl)
    typo = tmp_path / "typo.toml"
    typo.write_text(good.read_text() + "reaching_gian = 3.0\n")
    assert_usage_error(["simulate", "--surface", str(typo)], ["reaching_gian", "unknown key"])
    assert_usage_error(["simulate", "--surface", str(good), "--rate", "500"], ["1000 Hz", "500 Hz"])
    no_rate = tmp_path / "norate.toml"
    no_rate.write_text("\n".join(line for line in good.read_text().splitlines()
                                 if not line.startswith("rate")) + "\n")
    assert_usage_error(["simulate", "--surface", str(no_rate)], ["rate"])


def test_design_bad_input_exits_2(tmp_path):
    dist = tmp_path / "d.toml"
    dist.write_text("[body_mass]\nspread = 0.1\n")
    assert_usage_error(["design", "--spread", "0.1", "--distribution", str(dist)], ["--spread", "--distribution"])
    assert_usage_error(["design", "--voltage-limit", "1"], ["no robust", "1 V"])
    assert_usage_error(["design", "--spread", "1.5"], ["spread"])


def test_design_with_a_distribution_file(tmp_path):
    dist = tmp_path / "d.toml"
    dist.write_text("[back_emf_constant]\nspread = 0.3\n[body_mass]\nsigma = 0.05\n")
    out = twip_cli("design", "--distribution", str(dist), "--json")
    assert out.returncode == 0, out.stderr
    box = json.loads(out.stdout)["box"]
    assert box["back_emf_constant"] == 0.3 and abs(box["body_mass"] - 0.15) < 1e-12
    assert box["torque_constant"] == 0.2       # the others: the default spread


def test_robustness_has_the_robust_row_designed_for_the_studys_box():
    out = twip_cli("robustness", "--samples", "30", "--spread", "0.2", "--seed", "11", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    row = data["summary"]["smc-robust"]
    assert row["stay_up"] == 1.0 and row["settle_within"] == 1.0
    design = data["designs"]["smc-robust"]["design"]
    assert all(abs(w - 0.2) < 1e-12 for w in design["box"].values())
    assert data["summary"]["smc-designed"]["stay_up"] < row["stay_up"]


def test_surface_file_with_a_boolean_in_C_is_refused(tmp_path):
    path = tmp_path / "bool.toml"
    path.write_text("C = [[1, 2, 3, 1, 0, 0], [0, 0, 0, 0, true, 1]]\n")
    assert_usage_error(["simulate", "--surface", str(path)], ["true/false are not numbers"])
