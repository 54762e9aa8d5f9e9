"""The requests are the Python API of the commands (issue 30): for each command family, a request
run from Python gives what ``twip`` prints for the same options (the command line in a
subprocess), and a bad request is refused with the command line's message, word for word."""

from __future__ import annotations

import json

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.core.errors import InputError
from twip_codegen.core.progress import NULL, Progress

from .test_cli import twip_cli


def _stdout(*args) -> str:
    out = twip_cli(*args)
    assert out.returncode == 0, out.stderr
    return out.stdout


# --- model/: robots, linearize, rhs, errata, model ---

def test_robots_request_prints_what_twip_robots_prints():
    out = twip.run_robots(twip.RobotsRequest())
    names = [name for name, _, _ in out.presets]
    assert "nxtway-gs" in names and out.text is None
    lines = _stdout("robots").splitlines()
    assert [line.split()[0] for line in lines if not line.startswith(" ")] == names
    assert twip.run_robots(twip.RobotsRequest(keys=True)).text == _stdout("robots", "--keys")
    assert twip.run_robots(twip.RobotsRequest(template=True)).text == _stdout("robots", "--template")


@pytest.mark.parametrize("options, request_fields", [
    ((), {}),
    (("--model", "paper", "--omega", "0.5"), {"model": "paper", "omega": 0.5}),
])
def test_linearize_request_gives_the_json_of_twip_linearize(options, request_fields):
    out = twip.run_linearize(twip.LinearizeRequest(**request_fields))
    text = out.to_json()
    assert text + "\n" == _stdout("linearize", *options, "--json")
    data = json.loads(text)
    assert data["model"] == request_fields.get("model", "physics")
    assert np.array(data["A"]).shape == (6, 6) and np.array(data["B"]).shape == (6, 2)
    assert np.array_equal(np.array(data["A"]), out.A)


def test_the_paper_form_differs_from_the_physics_linearization():
    # The comparison above can fail: the two models' B differ (the paper's form drops terms).
    physics = twip.run_linearize(twip.LinearizeRequest())
    paper = twip.run_linearize(twip.LinearizeRequest(model="paper", omega=0.5))
    assert not np.allclose(physics.B, paper.B)


def test_rhs_request_with_vectors_as_numbers_gives_the_json_of_twip_rhs():
    cli = _stdout("rhs", "--x", "0,0.1,0.05,0,0,0", "--u", "1,-0.5", "--d", "0.2,0,1", "--json")
    out = twip.run_rhs(twip.RhsRequest(x=np.array([0, 0.1, 0.05, 0, 0, 0]), u=[1, -0.5], d=(0.2, 0, 1)))
    assert out.to_json() + "\n" == cli
    assert json.loads(cli)["status"] == "ok" and out.finite
    # no d is no force: a different x_dot than with d
    assert twip.run_rhs(twip.RhsRequest(x="0,0.1,0.05,0,0,0", u="1,-0.5")).to_json() + "\n" != cli


def test_rhs_request_overflowing_is_non_finite_and_null_as_on_the_command_line():
    cli = _stdout("rhs", "--x", "0,0.1,0,1e200,0,0", "--u", "1,1", "--json")
    out = twip.run_rhs(twip.RhsRequest(x=[0, 0.1, 0, 1e200, 0, 0], u="1,1"))
    assert out.to_json() + "\n" == cli and not out.finite
    assert json.loads(cli)["status"] == "non-finite"


def test_a_bad_rhs_request_is_refused_with_the_command_lines_message():
    err = twip_cli("rhs", "--x", "0,0.1,0", "--u", "1,1")
    assert err.returncode == 2
    with pytest.raises(InputError) as refused:
        twip.run_rhs(twip.RhsRequest(x=[0, 0.1, 0], u=[1, 1]))
    # the command line gets a text, the request numbers: the same count refused
    assert "--x must have 6 comma-separated numbers, got 3" in str(refused.value)
    assert "--x must have 6 comma-separated numbers, got 3" in err.stderr


def test_errata_and_model_requests_give_what_the_commands_print():
    errata = twip.run_errata(twip.ErrataRequest())
    assert errata.to_json() + "\n" == _stdout("errata", "--json")
    assert len(errata.rows) >= 1 and errata.document is None
    full = twip.run_errata(twip.ErrataRequest(full=True))
    assert full.document == _stdout("errata", "--full") and full.rows is None
    assert twip.run_model(twip.ModelRequest()).document == _stdout("model")


# --- control/: design, with a distribution file ---

@pytest.fixture
def distribution(tmp_path):
    path = tmp_path / "d.toml"
    path.write_text("[back_emf_constant]\nspread = 0.3\n[body_mass]\nsigma = 0.05\n")
    return str(path)


def test_design_request_reads_its_distribution_file_as_the_command_line_does(distribution):
    cli = _stdout("design", "--distribution", distribution, "--json")
    out = twip.run_design(twip.DesignRequest(distribution=distribution))
    assert out.to_json() + "\n" == cli
    box = out.report["box"]
    assert box["back_emf_constant"] == 0.3 and abs(box["body_mass"] - 0.15) < 1e-12
    # the file is used: the default box is another design
    default = twip.run_design(twip.DesignRequest())
    assert default.report["box"] != box and default.to_json() != out.to_json()
    assert default.to_json() + "\n" == _stdout("design", "--json")


def test_design_request_refuses_a_spread_and_a_file_and_a_missing_file(distribution, tmp_path):
    with pytest.raises(InputError) as both:
        twip.run_design(twip.DesignRequest(spread=0.1, distribution=distribution))
    err = twip_cli("design", "--spread", "0.1", "--distribution", distribution)
    assert err.returncode == 2 and err.stderr == f"twip design: error: {both.value}\n"
    missing = str(tmp_path / "none.toml")
    with pytest.raises(InputError) as absent:
        twip.run_design(twip.DesignRequest(distribution=missing))
    err = twip_cli("design", "--distribution", missing)
    assert err.returncode == 2 and err.stderr == f"twip design: error: {absent.value}\n"


def test_load_distributions_is_importable_where_it_was():
    from twip_codegen.control.distributions import load_distributions
    from twip_codegen.studies import robustness, robustness_setup
    assert robustness.load_distributions is load_distributions is robustness_setup.load_distributions


# --- studies/: margins, robustness, report ---

def test_margins_request_gives_the_json_of_twip_margins():
    from twip_codegen.studies.requests import MarginsOutcome, MarginsRequest, run_margins
    cli = _stdout("margins", "--controller", "lqr", "--json")
    out = run_margins(MarginsRequest(controller="lqr"))
    assert isinstance(out, MarginsOutcome) and out.to_json() + "\n" == cli
    assert json.loads(cli)["controller"] == "lqr"
    # another controller: other margins (the comparison can fail)
    assert run_margins(MarginsRequest(controller="none")).to_json() != out.to_json()


def test_robustness_request_gives_the_json_of_twip_robustness(distribution):
    from twip_codegen.studies.requests import RobustnessRequest, run_robustness
    options = ("--samples", "12", "--seed", "3", "--t-end", "2", "--distribution", distribution)
    cli = _stdout("robustness", *options, "--json")
    out = run_robustness(RobustnessRequest(samples=12, seed=3, t_end=2.0, distribution=distribution))
    assert out.to_json() + "\n" == cli
    assert json.loads(cli)["study"]["distributions"]["back_emf_constant"] == {"spread": 0.3}


def test_robustness_out_folder_holds_the_outcomes_json(tmp_path):
    from twip_codegen.studies.requests import RobustnessRequest, run_robustness
    out = run_robustness(RobustnessRequest(samples=8, seed=1, t_end=1.0, out=str(tmp_path / "rob")))
    assert (tmp_path / "rob" / "robustness.json").read_text() == out.to_json(indent=1) + "\n"


def test_report_request_writes_the_report_json_that_its_outcome_holds(tmp_path):
    from twip_codegen.studies.report import table_text
    from twip_codegen.studies.requests import ReportRequest, run_report
    cli = _stdout("report", "--out", str(tmp_path / "cli"), "--t-end", "1")
    out = run_report(ReportRequest(out=str(tmp_path / "py"), t_end=1.0))
    assert (tmp_path / "py" / "report.json").read_text() == out.to_json() + "\n"
    assert (tmp_path / "cli" / "report.json").read_text() == out.to_json() + "\n"
    assert cli.startswith(table_text(out.data) + "\n")


# --- the API: every run_* takes a Progress ---

def test_every_run_takes_a_progress(capsys):
    from twip_codegen.studies.requests import MarginsRequest, run_margins
    quiet = run_margins(MarginsRequest(controller="lqr"), NULL)
    assert capsys.readouterr().err == ""
    loud = run_margins(MarginsRequest(controller="lqr"), Progress("margins", enabled=True))
    assert "after" in capsys.readouterr().err          # the search's brackets, as `twip margins` shows them
    assert loud.data == quiet.data


def test_the_request_api_is_reachable_from_the_package():
    from twip_codegen.control import requests as control_requests
    from twip_codegen.model import requests as model_requests
    assert twip.run_design is control_requests.run_design and twip.DesignRequest is control_requests.DesignRequest
    assert twip.run_simulate is control_requests.run_simulate
    assert twip.run_linearize is model_requests.run_linearize
    for name in ("SimulateRequest", "run_simulate", "DesignRequest", "run_design", "RobotsRequest", "run_robots",
                 "LinearizeRequest", "run_linearize", "RhsRequest", "run_rhs", "ErrataRequest", "run_errata",
                 "ModelRequest", "run_model"):
        assert name in twip.__all__
