"""Figures people can read: the time axis fitted to the motion (compared with the settling times
``sim.metrics`` computes on its own), the 2 % band drawn, traces apart by style, legends outside
the axes, a caption under them, and an animation that covers the whole run with the motion at
real time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import twip_codegen as twip
from twip_codegen.sim.animation import animate, frame_indices
from twip_codegen.sim.metrics import settling_time
from twip_codegen.sim.plotting import BAND, motion_end
from twip_codegen.studies.report_figures import _styles, _widths


@pytest.fixture(scope="module")
def run():
    design = twip.Plant("nxtway-gs", "physics-linear")
    ctrl = twip.LQR(design)
    return twip.simulate(twip.Plant("nxtway-gs"), ctrl, [0, 0.1, 0, 0, 0, 0], t_end=10.0), ctrl


def test_the_time_axis_ends_after_the_last_settling_time(run):
    res, _ = run
    dt = res.t[1] - res.t[0]
    moved = [k for k in range(5) if np.max(np.abs(res.x[:, k])) > 1e-9]
    settle = max(settling_time(res.t, res.x[:, k], BAND, final=0.0) for k in moved)
    # settling_time gives the first sample after the last one outside the band; motion_end that one
    assert motion_end(res.t, res.x[:, :5]) == pytest.approx(1.5 * (settle - dt), abs=1e-9)
    assert 1.0 <= motion_end(res.t, res.x[:, :5]) < res.t[-1] / 2
    still = np.zeros((res.t.size, 5))                       # nothing moves: the first second
    assert motion_end(res.t, still) == 1.0


def test_plot_result_shows_band_styles_legend_outside_and_caption(run):
    res, ctrl = run
    fig = res.plot(u_max=ctrl.u_max)
    end = motion_end(res.t, res.x[:, :5])
    for ax in fig.axes:
        assert ax.get_xlim() == pytest.approx((0.0, end)) and ax.get_legend() is None
    moved = [k for k in range(5) if np.max(np.abs(res.x[:, k])) > 1e-9]
    assert moved == [0, 1, 2, 3]                                   # a straight run: the yaw is rounding
    assert all(fig.axes[k].patches for k in moved)                 # the shaded band of each moving state
    yaw = fig.axes[4]                                              # drawn as 0, and its title says so
    assert not yaw.patches and not np.any(yaw.get_lines()[0].get_ydata()) and "< 1e-9 rad" in yaw.get_title()
    assert yaw.get_ylim() == (-1.0, 1.0) and "rounding" in fig._supxlabel.get_text()
    voltages = fig.axes[5].get_lines()
    assert voltages[0].get_linestyle() != voltages[1].get_linestyle()   # V_L and V_R apart
    assert fig.legends and fig._supxlabel is not None and "band" in fig._supxlabel.get_text()


def test_report_traces_differ_in_style_colour_or_width():
    rows = {f"row{i}": None for i in range(40)}
    styles, colors = _styles(rows)
    assert len({(repr(styles[r]), colors[r]) for r in rows}) == len(rows)
    widths = list(_widths(rows).values())
    assert all(a > b for a, b in zip(widths, widths[1:]))


def test_the_animation_covers_the_whole_run_and_the_motion_at_real_time(run, tmp_path):
    res, _ = run
    end = motion_end(res.t, res.x[:, :5])
    frames = frame_indices(res.t, len(res.t) - 1, 15.0, 1.0, 150, end)
    assert frames[0] == 0 and frames[-1] == len(res.t) - 1          # the whole run
    moving = res.t[frames][res.t[frames] <= end]
    assert len(moving) >= np.floor(end * 15)                       # 15 frames per second of motion
    from PIL import Image
    with Image.open(animate(res, twip.load_robot("nxtway-gs"), tmp_path / "r.gif")) as im:
        assert im.n_frames == len(frames)


def test_report_study_figures_have_worded_titles_and_legends_off_the_data(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from twip_codegen.studies.margins import MARGINS
    from twip_codegen.studies.report_figures import _study_figures
    saved = {}
    real = Figure.savefig

    def keep(fig, path, *args, **kwargs):
        saved[Path(path).name] = fig
        return real(fig, path, *args, **kwargs)
    monkeypatch.setattr(Figure, "savefig", keep)
    names, total = ["smc-robust", "smc-designed", "lqr"], 20
    samples = [{"fell": False, "angle_settling_time": 0.5 + 0.01 * i} for i in range(total)]
    extra = {"margins": {n: {"margins": {k: 1.0 + i for k in MARGINS}} for i, n in enumerate(names)},
             "box": {"samples": total, "spread": 0.2,
                     "controllers": {n: {"samples": samples, "settled": 1.0} for n in names}}}
    assert _study_figures({"physics": {n: {} for n in names}}, extra, tmp_path) == ["margins.png", "robustness.png"]
    titles = [ax.get_title() for ax in saved["margins.png"].axes]
    assert len(titles) == len(MARGINS) and not any(key in t for t in titles for key in MARGINS), titles
    fig = saved["robustness.png"]                   # full bars reach the top: the legend is off the axes
    fig.canvas.draw()
    assert fig.legends and not any(ax.get_legend() for ax in fig.axes)
    box = fig.legends[0].get_window_extent()
    assert not any(box.overlaps(ax.get_window_extent()) for ax in fig.axes)
