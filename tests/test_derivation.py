"""The SymPy derivation against the paper's coefficients (1a)-(14a), symbolically and numerically."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from derive import paper
from derive.eliminate import DIST, U, X, nonlinear_state_space
from derive.errata import ENTRY_INDEX, errata_rows, expected_dimension, reference_robot, sliding_eigenvalues
from derive.linearize import closed_form, linear_model, substitute_definitions
from derive.symbols import PARAMETERS, omega
from derive.units import DimensionError, dimension, parse_unit

COEFFICIENTS = sorted(ENTRY_INDEX)


def entry(model, key):
    matrix, i, j = ENTRY_INDEX[key]
    return (model.A if matrix == "A" else model.B)[i, j]


def random_point(rng, with_omega=True):
    """A random physically plausible robot (log-uniform factors around NXTway-GS)."""
    base = reference_robot()
    point = {s: v * float(np.exp(rng.uniform(-1, 1))) for s, v in base.items()}
    for p in PARAMETERS:
        if p.constraint == "nonnegative":
            point[p.symbol] = float(rng.uniform(0, 2)) * (base[p.symbol] or 1e-3)
    if with_omega:
        point[omega] = float(rng.uniform(-1, 2))
    return point


@pytest.mark.parametrize("key", COEFFICIENTS)
def test_closed_form_equals_repaired_symbolically(key):
    # alpha, beta, gamma are free symbols here: the closed form itself must be the repair.
    assert sp.simplify(entry(closed_form(), key) - paper.REPAIRED[key]) == 0


@pytest.mark.parametrize("key", COEFFICIENTS)
def test_closed_form_equals_full_linearisation(key):
    derived = entry(linear_model("paper"), key)
    closed = substitute_definitions(entry(closed_form(), key))
    assert sp.simplify(sp.cancel(derived - closed)) == 0


def test_whole_paper_matrices_match_closed_form_numerically():
    rng = np.random.default_rng(1)
    lm, cf = linear_model("paper"), closed_form()
    # Both sides as float64 functions of the robot (sp.lambdify: 0.3 s for the 20 robots, where
    # .subs took 14 s CPU; measured worst relative difference 5e-15).
    symbols = sorted(random_point(np.random.default_rng(1)), key=str)
    pairs = [(sp.lambdify(symbols, M, "numpy"), sp.lambdify(symbols, N.applyfunc(substitute_definitions), "numpy"))
             for M, N in ((lm.A, cf.A), (lm.B, cf.B), (lm.E, cf.E))]
    for _ in range(20):
        point = random_point(rng)
        values = [point[s] for s in symbols]
        for full, closed in pairs:
            a, b = np.array(full(*values), dtype=float), np.array(closed(*values), dtype=float)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(a).max())


def test_paper_structure_zeros_and_A56():
    lm = linear_model("paper")
    zero = [(1, 0), (1, 3), (1, 4), (1, 5), (3, 0), (3, 3), (3, 4), (3, 5), (5, 0), (5, 3), (5, 4), (5, 5)]
    for i, j in zero:
        assert lm.A[i, j] == 0, (i, j)
    assert lm.A[4, 5] == 1 and lm.A[0, 1] == 1 and lm.A[2, 3] == 1


def test_physics_with_paper_assumptions_gives_paper_forward_pitch_block():
    # Independent wheels, absolute back-EMF, no losses == the paper form at omega = 1.
    indep = linear_model("paper-independent")
    cf = closed_form()
    for M, N in ((indep.A, cf.A), (indep.B, cf.B)):
        for i in range(4):
            for j in range(min(4, M.cols)):
                diff = M[i, j] - substitute_definitions(N[i, j]).subs(omega, 1)
                assert sp.simplify(diff) == 0, (i, j)


def test_paper_yaw_row_vanishes_at_omega_one_but_physics_yaw_does_not():
    cf = closed_form()
    assert sp.simplify(cf.A[5, 1].subs(omega, 1)) == 0 and sp.simplify(cf.A[5, 2].subs(omega, 1)) == 0
    phys = linear_model("physics")
    # Back-EMF and both frictions damp yaw in the physics model: A66 = -J/I of Yamamoto's yaw
    # equation, J = D^2/(2 r^2) (n^2 Km Ke/R + fm + fw), I = Mw D^2/2 + Jpd + D^2/(2 r^2)(Jw + n^2 Jm).
    P = {p.key: p.symbol for p in PARAMETERS}
    D, r, n = P["track_width"], P["wheel_radius"], P["gear_ratio"]
    J = D**2 / (2 * r**2) * (n**2 * P["torque_constant"] * P["back_emf_constant"] / P["armature_resistance"]
                             + P["motor_friction"] + P["floor_friction"])
    inertia = (P["wheel_mass"] * D**2 / 2 + P["body_yaw_inertia"]
               + D**2 / (2 * r**2) * (P["wheel_inertia"] + n**2 * P["rotor_inertia"]))
    assert sp.simplify(phys.A[5, 5] + J / inertia) == 0


def test_back_emf_column_is_proportional_to_B():
    # The structure NOTES relies on: A22 = -k B21, A42 = -k B41 with k = (1 + omega) Ke / r.
    cf = closed_form()
    P = {p.key: p.symbol for p in PARAMETERS}
    k = (1 + omega) * P["back_emf_constant"] / P["wheel_radius"]
    assert sp.simplify(cf.A[1, 1] + k * cf.B[1, 0]) == 0
    assert sp.simplify(cf.A[3, 1] + k * cf.B[3, 0]) == 0


@pytest.mark.parametrize("model", ["physics", "paper", "paper-independent"])
def test_every_derived_entry_has_the_right_unit(model):
    lm = linear_model(model)
    state_units = ["m", "m/s", "rad", "rad/s", "rad", "rad/s"]
    for name, M, col_units in (("A", lm.A, state_units), ("B", lm.B, ["V", "V"]),
                               ("E", lm.E, ["N", "N", "N"])):
        for i in range(6):
            for j in range(M.cols):
                if M[i, j] == 0:
                    continue
                want = parse_unit(state_units[i]) / parse_unit("s") / parse_unit(col_units[j])
                got = dimension(M[i, j])
                assert sp.simplify(got / want) == 1, f"{model} {name}[{i},{j}]: {got} != {want}"


@pytest.mark.parametrize("key", COEFFICIENTS)
def test_repaired_forms_have_the_right_unit(key):
    assert sp.simplify(dimension(paper.REPAIRED[key]) / expected_dimension(key)) == 1


def test_printed_forms_fail_the_units_check_where_inconsistent():
    failing = set()
    for key in COEFFICIENTS:
        expr = paper.printed_expression(key)
        if expr is None or expr == 0:
            continue
        try:
            ok = sp.simplify(dimension(expr) / expected_dimension(key)) == 1
        except DimensionError:
            ok = False
        if not ok:
            failing.add(key)
    assert failing == {"A22", "A23", "A42", "A62", "B21", "B22", "B41", "B42", "B61", "B62"}


def test_units_checker_catches_a_mixed_sum():
    P = {p.key: p.symbol for p in PARAMETERS}
    with pytest.raises(DimensionError):
        dimension(P["com_distance"] + P["body_mass"])
    assert dimension(P["gravity"] / P["com_distance"]) == parse_unit("s") ** -2


@pytest.mark.parametrize("key", ["A22", "A23", "A42", "A43", "A62", "B21", "B41", "B61", "B62"])
def test_printed_coefficient_really_differs_from_derived(key):
    rng = np.random.default_rng(7)
    point = random_point(rng)
    point.update({sp.Symbol("alpha", real=True): 0.7, sp.Symbol("beta", positive=True): 1.3,
                  sp.Symbol("gamma", positive=True): 0.01, sp.Symbol("M_we", positive=True): 0.05})
    printed = float(paper.printed_expression(key).subs(point))
    repaired = float(paper.REPAIRED[key].subs(point))
    assert not np.isclose(printed, repaired, rtol=1e-6)


@pytest.mark.parametrize("key", ["gamma", "beta", "alpha"])
def test_printed_helpers_agree(key):
    assert sp.simplify(paper.printed_expression(key) - paper.REPAIRED[key]) == 0


def test_nonlinear_model_equilibrium_and_instability():
    ss = nonlinear_state_space("physics")
    zero = {s: 0 for s in X + U + DIST}
    point = {**reference_robot(), **zero}
    assert all(float(v.subs(point)) == 0 for v in ss.rhs)
    tilted = dict(point)
    tilted[X[2]] = 0.05
    # Leaning forward, gravity tips it further forward: the upright position is unstable.
    assert float(ss.rhs[3].subs(tilted)) > 0


def test_printed_surface_is_unstable_on_the_reference_robot():
    subs = reference_robot()
    lm = linear_model("physics")
    A = np.array(lm.A.subs(subs), dtype=float)
    B = np.array(lm.B.subs(subs), dtype=float)
    C = np.array([paper.PRINTED_GAINS["Ca"], paper.PRINTED_GAINS["Cb"]])
    ev = sliding_eigenvalues(A, B, C)
    unstable = ev[ev.real > 0]
    # NOTES.md: 0.40 +- 2.56j for the NXTway-GS robot.
    np.testing.assert_allclose(sorted(unstable.imag), [-2.56, 2.56], atol=0.01)
    np.testing.assert_allclose(unstable.real, [0.40, 0.40], atol=0.01)


def test_errata_cover_every_discrepancy_of_the_notes():
    rows = errata_rows()
    where = " ".join(r.where for r in rows)
    for label in ["A22", "A23", "A42", "A43", "A62", "A63", "A56", "B21", "B41", "B61", "B62",
                  "(5)", "(7)", "(11)", "(13)", "(14) input", "delta, rho", "Ca, Cb", "Table II"]:
        assert label in where, label
    kinds = {r.kind for r in rows}
    assert kinds == {"OCR", "sign", "missing factor", "missing formula", "inconsistency"}
    sign_rows = {r.where.split()[0] for r in rows if r.kind == "sign" and r.where[0] in "AB"}
    assert sign_rows == {"A22", "A23", "A43"}
    assert all(r.confirmed.startswith("yes") for r in rows if r.where != "Table II")
