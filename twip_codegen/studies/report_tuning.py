"""The report's section on the controllers and their tuning rules: each controller's actual
numbers (surface and sliding poles, reaching gain and boundary layer, gains, closed-loop poles),
its design rule and the robust design's certificate (:func:`_tuning`).
"""

from __future__ import annotations

import numpy as np

from ..control.requests import poles_text
from ..model.plant import Plant
from ..model.robot import Robot
from ..sim.metrics import boundary_layer_of
from .comparison import BRYSON
from .table_ii import nonlinear_runs


def _poles_text(poles) -> str:
    """The report's poles: 3 significant digits (:func:`twip_codegen.control.requests.poles_text`)."""
    return poles_text(poles, digits=3, real_below=1e-12)


def _matrix_text(M) -> str:
    return "[" + "; ".join(" ".join(f"{v:.3g}" for v in row) for row in np.atleast_2d(M)) + "]"


def _tuning(comparison: dict, robot: Robot) -> tuple[dict, list[str]]:
    """Per column: the controller's actual numbers (surface and its sliding poles, reaching gain,
    boundary layer, K, closed-loop poles) and its design rule; for laws with a layer, the fraction
    of Table II's run spent outside it."""
    runs = nonlinear_runs(comparison)
    data, lines = {}, []
    for name, run in runs.items():
        ctrl, res = run["controller"], run["result"]
        fate = (f"from the paper's initial state it falls at {res.fall_time:.3g} s" if res.fell
                else "from the paper's initial state it stays up")
        if name == "uncontrolled":
            data[name] = {"fall_time": res.fall_time}
            lines.append(f"- **{name}**: no control; {fate}.")
            continue
        law = ctrl.law()
        c = law.constants
        entry = {"kind": law.kind, "voltage_limit": law.u_max}
        parts = []
        base = ctrl if law.kind == "smc" else getattr(ctrl, "smc", None)   # the sliding-mode surface
        if base is not None:
            report = getattr(base, "design_report", None)
            rule = ("the robust design over the box (twip design; sampled equivalent control)" if report
                    else {"smc-paper": "the paper's printed surface (Ca, Cb), |rho|, |delta|",
                          "smc-designed": "pole placement of the sliding dynamics, the paper's |rho|, |delta|"}
                    .get(name, "a surface file"))
            entry.update({"surface_rule": rule, "C": base.C, "sliding_poles": list(base.eigenvalues),
                          "reaching_gain": base.reaching_gain, "boundary_layer": base.boundary_layer})
            parts.append(f"surface: {rule}; C = {_matrix_text(base.C)}, sliding poles "
                         f"{_poles_text(base.eigenvalues)} 1/s")
            if report:
                from ..control.smc_design import check_design
                d = report.summary()
                entry["design"] = d
                if name == "smc-robust":
                    check = entry["check"] = check_design(Plant(robot, "physics-linear"), report)
                    parts.append(f"certificate checked on {check['rule']}: stayed up in {check['stayed_up']} "
                                 f"of {check['runs']} runs, angle settled in {check['settled']}, reaching "
                                 f"condition held for {check['reaching_held']} of {check['robots']} robots")
                parts.append(f"box +-{max(d['box'].values()):.0%} at {d['rate_hz']:g} Hz, input gain G in "
                             f"[{d['gain_range'][0]:.3g}, {d['gain_range'][1]:.3g}], mismatch bound "
                             f"{d['mismatch_bound']:.4g} 1/s, reaching gain = {d['margin']:g} x bound, "
                             f"layer by dt G_max k / phi = {d['rate_ratio']:g}, voltage needed "
                             f"{d['voltage_needed']:.3g} V")
            if law.kind != "sta":
                entry["reaching_rate"] = base.reaching_gain / base.boundary_layer
                parts.append(f"reaching gain k = {base.reaching_gain:.4g}, boundary layer phi = "
                             f"{base.boundary_layer:.4g} (k/phi = {base.reaching_gain / base.boundary_layer:.3g} 1/s)")
        if law.kind == "ismc":
            entry.update({"integral_rate": ctrl.integral_rate, "surface_rate": ctrl.surface_rate})
            parts.append(f"integral rate lambda = {ctrl.integral_rate:.3g} 1/s, surface rate eta = "
                         f"{ctrl.surface_rate:.3g} 1/s")
        if law.kind == "sta":
            entry.update({"root_gain": np.asarray(ctrl.root_gain), "integral_gain": np.asarray(ctrl.integral_gain),
                          "perturbation_rate": ctrl.perturbation_rate})
            parts.append(f"k1 = {_matrix_text(ctrl.root_gain)}, k2 = {_matrix_text(ctrl.integral_gain)} "
                         f"(L from |d_dot| <= {ctrl.perturbation_rate:.3g} V/s)")
        K = c.get("K")
        if K is not None:
            entry["K"] = K
            parts.append(f"K = {_matrix_text(K)}")
        if "Ki" in c:
            entry["Ki"] = c["Ki"]
            parts.append(f"K_i = {_matrix_text(c['Ki'])}")
        rule = getattr(ctrl, "rule", None) or ctrl.summary().get("rule")
        if rule:
            entry["rule"] = rule
            parts.append(f"rule: {rule}")
        source = ctrl.summary().get("source")
        if source:                      # published gains (nxtosek), not a design rule
            entry["source"] = source
            parts.append(f"gains: {source}, not redesigned for this robot, rate or limit")
        if law.kind in ("linear", "lqi") and name != "smc-linear":
            entry["closed_loop_poles"] = list(ctrl.eigenvalues)
            if not source:
                entry["bryson"] = list(BRYSON)
                parts.append(f"Bryson scales {', '.join(f'{v:g}' for v in BRYSON)} (SI), R = I/{law.u_max:g}^2")
            parts.append(f"closed-loop poles {_poles_text(ctrl.eigenvalues)} 1/s")
        if name == "smc-linear":
            parts.append(f"closed-loop poles {_poles_text(ctrl.eigenvalues)} 1/s")
        layer = boundary_layer_of(ctrl)
        if layer is not None:
            from ..sim.metrics import outside_layer_fraction
            frac = outside_layer_fraction(res.sigma, layer)
            entry["outside_layer_fraction"] = frac
            inside = frac is not None and frac < 0.01
            if not inside:
                what = ""
            elif law.kind == "ismc":        # its integral z is a state of the law: not row smc-linear's law
                what = (": inside its layer it acts as a linear law on x and its integral z (the integral sliding "
                        "surface s = C x + z), not as row smc-linear")
            else:
                what = (": it acts as its inner linear law K + (k/phi) M C"
                        + (" (row smc-linear)" if str(entry.get("surface_rule", "")).startswith("the robust") else ""))
            parts.append(f"outside its boundary layer (any |sigma_i| > phi) in {frac:.2%} of Table II's samples" + what)
        data[name] = entry
        lines.append(f"- **{name}** ({law.kind}): " + "; ".join(parts) + f"; {fate}.")
    return data, lines
