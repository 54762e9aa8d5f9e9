"""An animation of the robot from a simulation result: side view and top view.

Side view: the wheel (radius ``r``) rolling along the ground and the body, a segment of length
``2 l`` (``l`` the centre-of-mass distance, marked) at the pitch ``theta_p`` from the vertical.
Top view: the wheel axle (track ``D``) and the heading, at the planar position obtained by
integrating ``Xr_dot`` along the heading ``delta`` (:func:`planar_path`).

Written as a GIF with Pillow (which comes with matplotlib), blitting each frame over a background
drawn once, or as MP4 through matplotlib's ``FFMpegWriter`` when the file name ends in ``.mp4``
and ffmpeg is available.  Needs the ``[plot]`` extra.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.errors import InputError
from ..core.extras import require

__all__ = ["planar_path", "animate", "frame_indices"]


def planar_path(t, x) -> tuple[np.ndarray, np.ndarray]:
    """Position of the axle's midpoint on the floor, m, shapes (n+1,) each.

    ``p_x' = Xr_dot cos(delta)``, ``p_y' = Xr_dot sin(delta)`` from ``(0, 0)``, integrated by the
    trapezoidal rule: the same operations in the same order as
    :func:`scipy.integrate.cumulative_trapezoid` (``initial=0``), so the same numbers bit for bit
    (a test compares them), without importing ``scipy.integrate`` (about 0.25 s) for one sum.
    """
    t, x = np.asarray(t, float), np.asarray(x, float)
    speed, heading = x[:, 1], x[:, 4]
    d = np.diff(t)

    def cumulative(y):
        return np.concatenate([[0.0], np.cumsum(d * (y[1:] + y[:-1]) / 2.0)])
    return cumulative(speed * np.cos(heading)), cumulative(speed * np.sin(heading))


def frame_indices(t, fell_index: int, fps: float, speed: float, max_frames: int,
                  motion_end: float | None = None) -> np.ndarray:
    """Sample indices shown, one per frame, up to the last sample before a fall: ``speed`` seconds
    of simulation per second of video, at most ``max_frames`` (then faster). With ``motion_end``
    (s, before the end: :func:`twip_codegen.sim.plotting.motion_end`), the motion up to it plays at
    ``speed`` and the still rest of the run 10 times faster, so that the whole run is shown and
    the motion is not over in a few frames."""
    t = np.asarray(t, float)
    start, end = t[0], t[fell_index]
    n_all = int(np.floor((end - start) / speed * fps) + 1)
    if motion_end is None or not start < motion_end < end or n_all <= max_frames:
        times = np.linspace(start, end, int(min(max_frames, max(2, n_all))))
    else:
        n_move = int(np.floor((motion_end - start) / speed * fps) + 1)
        n_rest = int(np.ceil((end - motion_end) / (10 * speed) * fps))
        if n_move + n_rest > max_frames:                 # both parts faster, in proportion
            n_move = max(2, int(round(n_move * max_frames / (n_move + n_rest))))
            n_rest = max(1, max_frames - n_move)
        times = np.concatenate([np.linspace(start, motion_end, n_move),
                                np.linspace(motion_end, end, n_rest + 1)[1:]])
    return np.unique(np.searchsorted(t, times).clip(0, fell_index))


def animate(result, robot, path, fps: float = 15.0, speed: float = 1.0, max_frames: int = 150,
            dpi: int = 72, title: str | None = None) -> Path:
    """Write an animation of one trajectory.

    Parameters
    ----------
    result : Result
        One trajectory (x of shape (n+1, 6)); it ends at a fall if there was one.
    robot : Robot
        For the wheel radius, the centre-of-mass distance and the track width.
    path : str or Path
        ``*.gif`` (Pillow) or ``*.mp4`` (ffmpeg); written to a temporary name, then renamed.
    fps : float
        Frames per second of the video.
    speed : float
        Seconds of simulation per second of video (raised when ``max_frames`` would be exceeded),
        while the robot moves; once it is still (the states within their 2 % bands,
        :func:`twip_codegen.sim.plotting.motion_end`) the rest of the run plays 10 times faster, so
        that the animation covers the whole run.
    max_frames : int
    dpi : int
    title : str, optional
        Shown above both views (e.g. the controller's name).

    Returns
    -------
    Path
        The file written.
    """
    require("matplotlib.figure", "the robot animation")
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle

    x = np.asarray(result.x, float)
    if x.ndim != 2 or x.shape[1] != 6:
        raise InputError(f"animate takes one trajectory, x of shape (n+1, 6); got {x.shape}")
    path = Path(path)
    suffix = path.suffix.lower()
    writer = None
    if suffix == ".mp4":
        from matplotlib import animation  # only here: its import costs about 0.25 s
        if not animation.writers.is_available("ffmpeg"):
            raise InputError(f"{path}: MP4 needs ffmpeg on the PATH; write a .gif instead")
        writer = animation.FFMpegWriter(fps=fps)
    elif suffix != ".gif":
        raise InputError(f"{path}: the animation is written as .gif or .mp4, not {suffix or 'no suffix'!r}")
    from ..core.files import output_file
    output_file(path, "animation")        # before the frames are drawn
    finite = np.all(np.isfinite(x), axis=1)
    last = int(np.nonzero(finite)[0][-1])
    t = np.asarray(result.t, float)
    px, py = planar_path(t[: last + 1], x[: last + 1])
    from .plotting import motion_end
    still = None if result.fell else motion_end(t[: last + 1], x[: last + 1, :5])
    frames = frame_indices(t, last, fps, speed, max_frames, still)

    par = robot.parameters
    radius, com_distance, track = par["wheel_radius"], par["com_distance"], par["track_width"]
    # A fixed layout: a layout engine would be recomputed for every frame.
    fig = Figure(figsize=(8, 3.4))
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.15, top=0.9, wspace=0.3)
    side, top = fig.subplots(1, 2)
    if title:
        fig.suptitle(title, fontsize=9)
    xr = x[: last + 1, 0]
    reach = 2 * com_distance + radius
    side.set_xlim(xr.min() - reach, xr.max() + reach)
    side.set_ylim(-0.1 * reach, 1.25 * reach)
    side.axhline(0.0, color="0.4", linewidth=1)
    side.set_aspect("equal")
    side.set_title("side view")
    side.set_xlabel("Xr (m)")
    wheel = side.add_patch(Circle((0, radius), radius, fill=False, linewidth=2, color="C0"))
    (body,) = side.plot([], [], linewidth=4, color="C1", solid_capstyle="round")
    (com,) = side.plot([], [], "o", color="k", markersize=4)
    span = max(np.ptp(px), np.ptp(py), 2 * track)
    cx, cy = (px.max() + px.min()) / 2, (py.max() + py.min()) / 2
    top.set_xlim(cx - span / 2 - track, cx + span / 2 + track)
    top.set_ylim(cy - span / 2 - track, cy + span / 2 + track)
    top.set_aspect("equal")
    top.set_title("top view")
    top.set_xlabel("x (m)")
    top.set_ylabel("y (m)")
    (trace,) = top.plot([], [], color="0.6", linewidth=1)
    (axle,) = top.plot([], [], linewidth=2, color="C0")
    (heading,) = top.plot([], [], linewidth=2, color="C1")
    label = side.text(0.02, 0.95, "", transform=side.transAxes, va="top", fontsize=8)

    moving = (wheel, body, com, trace, axle, heading, label)
    for artist in moving:
        artist.set_animated(True)

    def draw_frame(k):
        xk, pitch, yaw = x[k, 0], x[k, 2], x[k, 4]
        wheel.center = (xk, radius)
        body.set_data([xk, xk + 2 * com_distance * np.sin(pitch)], [radius, radius + 2 * com_distance * np.cos(pitch)])
        com.set_data([xk + com_distance * np.sin(pitch)], [radius + com_distance * np.cos(pitch)])
        across = np.array([-np.sin(yaw), np.cos(yaw)]) * track / 2
        ahead = np.array([np.cos(yaw), np.sin(yaw)]) * track / 2
        trace.set_data(px[: k + 1], py[: k + 1])
        axle.set_data([px[k] - across[0], px[k] + across[0]], [py[k] - across[1], py[k] + across[1]])
        heading.set_data([px[k], px[k] + ahead[0]], [py[k], py[k] + ahead[1]])
        label.set_text(f"t = {t[k]:.2f} s" + ("  (fell)" if result.fell and k == last else ""))

    from ..core.files import atomic_file
    with atomic_file(path, "animation", suffix=f".tmp{path.suffix}") as tmp:
        if suffix == ".gif":
            # Blitting: the axes, ticks and labels are drawn once; each frame redraws only the
            # moving artists over that background (a full redraw per frame is ~10x slower).
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from PIL import Image
            fig.set_dpi(dpi)
            canvas = FigureCanvasAgg(fig)
            canvas.draw()
            background = canvas.copy_from_bbox(fig.bbox)
            images, palette = [], None
            for k in frames:
                canvas.restore_region(background)
                draw_frame(k)
                for artist in moving:
                    fig.draw_artist(artist)
                frame = Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy())
                # One palette, from the first frame: mapping to it is much faster than an
                # adaptive palette per frame, and the colours do not change.
                palette = palette or frame.quantize(colors=32)
                images.append(frame.quantize(palette=palette, dither=Image.Dither.NONE))
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(round(1000 / fps)), loop=0)
        else:
            for artist in moving:
                artist.set_animated(False)
            with writer.saving(fig, str(tmp), dpi):
                for k in frames:
                    draw_frame(k)
                    writer.grab_frame()
    return path
