"""python-control, dict and MATLAB interop; figures and the robot animation."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.io import loadmat

import twip_codegen as twip
from twip_codegen.model.generated import INPUT_NAMES, STATE_NAMES
from twip_codegen.sim import interop
from twip_codegen.sim.animation import animate, planar_path

X0 = np.array([-0.05, 0.1, 0.02, 0.0, 0.1, -0.2])


@pytest.fixture(scope="module")
def design():
    return twip.Plant("nxtway-gs", "physics-linear")


def random_robot(rng, nominal):
    """A physically consistent robot: every parameter scaled by up to +-30 % (validated on load)."""
    keys = [k for k in nominal.parameters if k not in ("gravity", "gear_ratio")]
    return nominal.scaled({k: float(f) for k, f in zip(keys, rng.uniform(0.7, 1.3, len(keys)))})


def test_to_nlsys_names_dynamics_and_linearisation(nxtway):
    plant = twip.Plant(nxtway, "physics")
    sys = plant.to_nlsys()
    assert sys.state_labels == list(STATE_NAMES) and sys.output_labels == list(STATE_NAMES)
    assert sys.input_labels == list(INPUT_NAMES) and sys.isctime()
    x, u = np.array([0.1, 0.2, 0.3, -0.4, 0.5, 0.6]), np.array([1.5, -2.0])
    np.testing.assert_array_equal(sys.dynamics(0.0, x, u), plant.rhs(x, u))
    # python-control's numerical linearisation (finite differences) against the generated Jacobian.
    lin = control.linearize(sys, np.zeros(6), np.zeros(2))
    A, B = twip.Plant(nxtway, "physics-linear").linearize()
    np.testing.assert_allclose(lin.A, A, rtol=1e-5, atol=1e-6 * np.abs(A).max())
    np.testing.assert_allclose(lin.B, B, rtol=1e-5, atol=1e-6 * np.abs(B).max())


@pytest.mark.parametrize("model", ["physics", "physics-linear"])
def test_to_nlsys_disturbance_inputs(nxtway, model):
    plant = twip.Plant(nxtway, model)
    sys = plant.to_nlsys(disturbance=True)
    assert sys.input_labels == [*INPUT_NAMES, "F_L", "F_R", "F_p"]
    x, u, d = np.array([0.1, 0.2, 0.3, -0.4, 0.5, 0.6]), np.array([1.5, -2.0]), np.array([0.3, -0.2, 0.7])
    np.testing.assert_array_equal(sys.dynamics(0.0, x, np.r_[u, d]), plant.rhs(x, u, d))
    assert not np.array_equal(plant.rhs(x, u, d), plant.rhs(x, u))


@pytest.mark.parametrize("seed", [None, 1, 2])
@pytest.mark.parametrize("kind", ["lqr", "smc", "lqi", "ismc"])
def test_sampled_controller_iosys_closed_loop_equals_simulate(nxtway, kind, seed):
    """python-control: exact ZOH discretisation (c2d) of the linear plant, interconnected by name
    with the controller's I/O system, against simulate's RK4 (10 substeps: its error on the fastest
    mode, |lambda| dt/10 < 0.05, is below 1e-8 per step)."""
    robot = nxtway if seed is None else random_robot(np.random.default_rng(seed), nxtway)
    plant = twip.Plant(robot, "physics-linear")
    dt = 1e-3
    ctrl = {"lqr": lambda: twip.LQR(plant), "smc": lambda: twip.SlidingMode.design(plant),
            "lqi": lambda: twip.LQI(plant, dt=dt),
            "ismc": lambda: twip.IntegralSlidingMode(twip.SlidingMode.design(plant), dt=dt)}[kind]()
    csys = interop.controller_iosys(ctrl, dt)
    assert csys.isdtime() and csys.dt == dt and csys.nstates == (0 if kind in ("lqr", "smc") else
                                                                 ctrl.law().state_size + 1)
    loop = control.interconnect([control.c2d(plant.to_statespace(), dt, "zoh"), csys], inplist=[],
                                outlist=list(STATE_NAMES) + list(INPUT_NAMES))
    steps = 2000
    x0 = np.r_[X0, np.zeros(loop.nstates - 6)]          # the controller's state starts reset
    resp = control.input_output_response(loop, np.arange(steps + 1) * dt, 0, X0=x0)
    res = twip.simulate(plant, ctrl, X0, t_end=steps * dt, dt=dt, substeps=10)
    assert not res.fell
    scale = np.abs(res.x).max(axis=0)
    np.testing.assert_allclose(resp.outputs[:6].T, res.x, rtol=0, atol=1e-6 * scale.max())
    np.testing.assert_allclose(resp.outputs[6:].T, res.u, rtol=0, atol=1e-6 * np.abs(res.u).max())


def test_controller_iosys_output_is_the_law_in_numpy(design):
    """The compiled law through the I/O system against eqs. (15)-(23) with saturation, in numpy."""
    ctrl = twip.SlidingMode.design(design)
    law = ctrl.law()
    csys = interop.controller_iosys(ctrl, 0.01)
    rng = np.random.default_rng(3)
    for x in rng.normal(scale=[0.1, 0.3, 0.1, 0.5, 0.3, 0.5], size=(20, 6)):
        sigma = law.C @ x
        u = -law.K @ x - law.M @ (law.reaching_gain * sigma / (np.abs(sigma) + law.boundary_layer))
        want = np.clip(u, -law.u_max, law.u_max)
        np.testing.assert_allclose(csys.output(0.0, [], x), want, rtol=1e-12, atol=1e-12)


def test_controller_iosys_rejects_bad_dt(design):
    with pytest.raises(twip.InputError, match="dt"):
        interop.controller_iosys(twip.LQR(design), 0.0)


@pytest.fixture(scope="module")
def result(design):
    return twip.simulate(twip.Plant(design.robot), twip.SlidingMode.design(design), X0, t_end=2.0)


def test_timeresponse_has_named_traces(result):
    resp = result.to_timeresponse()
    assert isinstance(resp, control.TimeResponseData)
    assert resp.output_labels == list(STATE_NAMES) and resp.input_labels == list(INPUT_NAMES)
    np.testing.assert_array_equal(resp.time, result.t)
    for k in range(6):
        np.testing.assert_array_equal(resp.outputs[k], result.x[:, k])
        np.testing.assert_array_equal(resp.states[k], result.x[:, k])
    np.testing.assert_array_equal(resp.inputs[1], result.u[:, 1])
    # python-control's step_info finds the same peak of theta_p as the toolkit's metric.
    info = control.step_info(result.x[:, 2], T=result.t)
    from twip_codegen.sim.metrics import peak
    assert info["Peak"] == pytest.approx(abs(peak(result.t, result.x[:, 2])[0]), rel=1e-12)


def test_batch_timeresponse_is_multi_trace(design):
    x0 = np.array([X0, 2 * X0, -X0])
    res = twip.simulate(twip.Plant(design.robot), twip.LQR(design), x0, t_end=1.0)
    resp = res.to_timeresponse()
    assert resp.ntraces == 3 and resp.outputs.shape == (6, 3, res.t.size)
    np.testing.assert_array_equal(resp.outputs[2, 1], res.x[1, :, 2])
    np.testing.assert_array_equal(resp.inputs[0, 2], res.u[2, :, 0])


def test_dict_has_every_signal_with_its_unit(result):
    data = result.to_dict()
    assert list(data["signals"]) == ["t", *STATE_NAMES, *INPUT_NAMES, "sigma_1", "sigma_2"]
    assert data["units"]["theta_p"] == "rad" and data["units"]["Xr_dot"] == "m/s" and data["units"]["V_L"] == "V"
    np.testing.assert_array_equal(data["signals"]["delta_dot"], result.x[:, 5])
    np.testing.assert_array_equal(data["signals"]["sigma_2"], result.sigma[:, 1])
    assert data["fell"] is False


def test_mat_file_round_trip(tmp_path, result, design):
    ctrl = twip.SlidingMode.design(design)
    path = interop.save_mat(tmp_path / "twip.mat", results={"smc-designed": result},
                            plants={"linear": design}, controllers={"smc": ctrl})
    m = loadmat(path, simplify_cells=True)
    np.testing.assert_array_equal(m["smc_designed"]["theta_p"], result.x[:, 2])
    np.testing.assert_array_equal(m["smc_designed"]["t"], result.t)
    assert m["smc_designed"]["units"]["Xr"] == "m"
    A, B = design.linearize()
    np.testing.assert_array_equal(m["linear"]["A"], A)
    np.testing.assert_array_equal(m["linear"]["B"], B)
    np.testing.assert_array_equal(m["linear"]["E"], design.disturbance_matrix)
    assert list(m["linear"]["state_names"]) == list(STATE_NAMES)
    np.testing.assert_array_equal(m["smc"]["K"], ctrl.K)
    assert m["smc"]["reaching_gain"] == ctrl.reaching_gain
    assert not list(tmp_path.glob("*.tmp"))


def test_plot_returns_a_figure_without_touching_the_backend(result):
    import matplotlib
    from matplotlib.figure import Figure
    before = matplotlib.get_backend()
    fig = result.plot()
    assert isinstance(fig, Figure) and len(fig.axes) == 6
    np.testing.assert_array_equal(fig.axes[2].lines[0].get_ydata(), result.x[:, 2])
    assert matplotlib.get_backend() == before


def test_planar_path_of_a_constant_turn_is_a_circle():
    """Speed v and yaw rate w constant: the axle's midpoint runs on a circle of radius v / w."""
    v, w, dt = 0.2, 0.5, 1e-3
    t = np.arange(int(4 / dt) + 1) * dt
    x = np.zeros((t.size, 6))
    x[:, 1], x[:, 4], x[:, 5] = v, w * t, w
    px, py = planar_path(t, x)
    # Trapezoidal rule: error <= T dt^2 max|f''| / 12 = 4 * 1e-6 * v w^2 / 12.
    tol = 4 * dt**2 * v * w**2 / 12
    np.testing.assert_allclose(px, v / w * np.sin(w * t), atol=tol)
    np.testing.assert_allclose(py, v / w * (1 - np.cos(w * t)), atol=tol)


def test_planar_path_is_scipys_trapezoid_bit_for_bit():
    """planar_path's own sum against scipy.integrate.cumulative_trapezoid: the same numbers,
    bit for bit, on a random trajectory with uneven steps."""
    from scipy.integrate import cumulative_trapezoid
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(1e-4, 2e-3, 3001))
    x = rng.standard_normal((t.size, 6))
    px, py = planar_path(t, x)
    np.testing.assert_array_equal(px, cumulative_trapezoid(x[:, 1] * np.cos(x[:, 4]), t, initial=0.0))
    np.testing.assert_array_equal(py, cumulative_trapezoid(x[:, 1] * np.sin(x[:, 4]), t, initial=0.0))


def test_animation_gif_frames(tmp_path, result, design):
    from PIL import Image
    path = animate(result, design.robot, tmp_path / "robot.gif", fps=10, max_frames=12)
    with Image.open(path) as im:
        assert im.n_frames == 12
        im.seek(0)
        first = np.asarray(im.convert("RGB"), dtype=int)
        im.seek(11)
        last = np.asarray(im.convert("RGB"), dtype=int)
    assert np.abs(first - last).sum() > 0     # the robot moved
    with pytest.raises(twip.InputError, match=".gif or .mp4"):
        animate(result, design.robot, tmp_path / "robot.avi")


def test_animation_stops_at_a_fall(tmp_path, design):
    res = twip.simulate(twip.Plant(design.robot), twip.Uncontrolled(), [0, 0, 0.1, 0, 0, 0], t_end=3.0)
    assert res.fell
    from PIL import Image
    last_up = res.t[np.all(np.isfinite(res.x), axis=1)][-1]
    assert last_up < 2.0
    with Image.open(animate(res, design.robot, tmp_path / "fall.gif", max_frames=400, fps=100)) as im:
        # 100 frames per simulated second up to the fall, not over the whole 3 s.
        assert im.n_frames == int(np.floor(last_up * 100 + 1e-9)) + 1
