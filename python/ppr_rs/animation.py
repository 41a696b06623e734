"""The robot animated: GIF (Pillow) or MP4 (ffmpeg) of one or several simulation results.

Each panel draws, in the plane and to scale:

* the base as a square plate of side ``a = sqrt(6 I / M)`` (the side of a uniform square of
  mass ``M`` whose moment of inertia about its centre is ``I``; capped at ``1.5 l`` so that the
  arm's tip stays outside it), centred at ``(xB, yB)`` and rotated by ``theta``, with a tick
  along its heading;
* the arm from the base centre to its tip mass at ``(xB + l cos theta2, yB + l sin theta2)``;
* the torsional spring between them as a coil: a spiral whose inner end leaves the body along
  ``theta`` and whose outer end meets the arm at ``theta2``, so it winds up as the arm deflects;
* the desired configuration ``q_ref`` (base, heading and arm) as a dashed grey ghost;
* fading trails of the tip and the base over the last ``trail`` seconds; a clock.

The parameters come from ``res.meta["plant"]`` (set by :func:`ppr_rs.simulate` and kept by
``SimResult.save``/``load``), else ``RobotParams()``, unless ``params=`` is given.
:func:`build` creates the figure and its per-frame update without writing anything (the
artists can be inspected); :func:`animate` writes the file atomically.
"""

from __future__ import annotations

import dataclasses
import math
import os
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ._checks import check_instance, check_real
from ._io import atomic_file
from .params import RobotParams
from .result import SimResult

if TYPE_CHECKING:
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon
    from matplotlib.text import Text

__all__ = [
    "RobotAnimation",
    "animate",
    "arm_points",
    "body_corners",
    "body_side",
    "build",
    "spring_points",
]

FloatArray = npt.NDArray[np.float64]

#: Colour of each controller kind (as in :mod:`ppr_rs.plotting`).
_COLORS = {"pbc": "tab:blue", "flatness": "tab:orange"}
_CYCLE = ("tab:green", "tab:red", "tab:purple", "tab:brown")
_GREY = np.array([0.35, 0.35, 0.35])
#: Turns of the drawn coil spring at zero deflection.
SPRING_TURNS = 2.0
#: Points of the drawn coil.
SPRING_POINTS = 60
#: Segments of each drawn trail.
TRAIL_POINTS = 60
#: Colours of the GIF palette (a shared adaptive palette keeps the file small).
GIF_COLORS = 64


# ---------------------------------------------------------------------- geometry
def body_side(params: RobotParams) -> float:
    """Side ``a`` [m] of the square drawn for the base: ``min(sqrt(6 I / M), 1.5 l)``."""
    return min(math.sqrt(6.0 * params.I / params.M), 1.5 * params.l)


def body_corners(x: float, y: float, theta: float, side: float) -> FloatArray:
    """Corners (4, 2) [m] of the square of ``side`` centred at ``(x, y)``, rotated by ``theta``."""
    h = 0.5 * side
    local = np.array([(h, h), (-h, h), (-h, -h), (h, -h)])
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(local @ rot.T + np.array([x, y]), dtype=np.float64)


def arm_points(x: float, y: float, theta2: float, length: float) -> FloatArray:
    """The arm (2, 2) [m]: base centre, then the tip at ``length`` along ``theta2``."""
    return np.array([(x, y), (x + length * math.cos(theta2), y + length * math.sin(theta2))])


def spring_points(
    x: float, y: float, theta: float, theta2: float, r_in: float, r_out: float
) -> FloatArray:
    """The coil (n, 2) [m]: a spiral from radius ``r_in`` at ``theta`` to ``r_out`` at
    ``theta2``, winding :data:`SPRING_TURNS` turns plus the deflection."""
    u = np.linspace(0.0, 1.0, SPRING_POINTS)
    ang = theta + u * (2.0 * math.pi * SPRING_TURNS + (theta2 - theta))
    r = r_in + (r_out - r_in) * u
    return np.stack([x + r * np.cos(ang), y + r * np.sin(ang)], axis=1)


# ---------------------------------------------------------------------- the figure
@dataclasses.dataclass
class Panel:
    """The artists of one result's panel (updated in place by :meth:`RobotAnimation.update`)."""

    label: str
    result: SimResult
    rgb: FloatArray
    params: RobotParams
    side: float
    body: Polygon
    heading: Line2D
    arm: Line2D
    tip: Line2D
    spring: Line2D
    ghost_body: Polygon | None
    ghost_arm: Line2D | None
    tip_trail: LineCollection
    base_trail: LineCollection
    clock: Text


@dataclasses.dataclass
class RobotAnimation:
    """A figure with one panel per result and the frame schedule.

    Attributes
    ----------
    fig : matplotlib.figure.Figure
        The figure (no ``pyplot``), drawn on an Agg canvas.
    panels : list of Panel
        One per result, in order.
    times : ndarray, shape (n_frames,)
        Simulated time [s] shown by each frame: ``t0 + i * speed / fps``.
    fps : float
        Frames per second of the video.
    trail : float
        Length of the trails [s of simulated time].
    """

    fig: Figure
    panels: list[Panel]
    times: FloatArray
    fps: float
    trail: float

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.times.size)

    def update(self, frame: int) -> None:
        """Set every artist to frame ``frame`` (0 .. n_frames - 1)."""
        t = float(self.times[frame])
        for p in self.panels:
            res = p.result
            i = _sample(res.t, t)
            x, y, th, th2 = (float(v) for v in res.q[i])
            p.body.set_xy(body_corners(x, y, th, p.side))
            p.heading.set_data(*arm_points(x, y, th, 0.5 * p.side).T)
            arm = arm_points(x, y, th2, p.params.l)
            p.arm.set_data(*arm.T)
            p.tip.set_data([arm[1, 0]], [arm[1, 1]])
            p.spring.set_data(*spring_points(x, y, th, th2, 0.08 * p.side, 0.3 * p.side).T)
            if p.ghost_body is not None and p.ghost_arm is not None:
                xr, yr, thr, th2r = (float(v) for v in res.q_ref[i])
                p.ghost_body.set_xy(body_corners(xr, yr, thr, p.side))
                p.ghost_arm.set_data(*arm_points(xr, yr, th2r, p.params.l).T)
            lo = _sample(res.t, t - self.trail)
            idx = np.unique(np.linspace(lo, i, TRAIL_POINTS).round().astype(np.intp))
            base = res.q[idx, :2]
            tips = base + p.params.l * np.stack([np.cos(res.q[idx, 3]), np.sin(res.q[idx, 3])], 1)
            for coll, pts, rgb in ((p.tip_trail, tips, p.rgb), (p.base_trail, base, _GREY)):
                nseg = len(pts) - 1
                coll.set_segments(list(np.stack([pts[:-1], pts[1:]], axis=1)) if nseg > 0 else [])
                # Fading: older segments blend into the white background.
                colors = np.ones((max(nseg, 0), 4))
                colors[:, :3] = 1.0 - np.linspace(0.08, 1.0, max(nseg, 0))[:, None] * (1.0 - rgb)
                coll.set_color(colors)  # type: ignore[arg-type]
            p.clock.set_text(f"t = {res.t[i]:5.1f} s")


def _sample(t: FloatArray, when: float) -> int:
    """Index of the recorded sample nearest to ``when`` (clamped to the record)."""
    j = int(np.searchsorted(t, when))
    if j <= 0:
        return 0
    if j >= t.size:
        return int(t.size - 1)
    return j if (t[j] - when) < (when - t[j - 1]) else j - 1


def _params_of(res: SimResult, params: RobotParams | None) -> RobotParams:
    if params is not None:
        return params
    plant = res.meta.get("plant")
    return plant if isinstance(plant, RobotParams) else RobotParams()


def _results(res: Any) -> dict[str, SimResult]:
    if isinstance(res, SimResult):
        lab = res.meta.get("controller") or res.meta.get("kind") or "result"
        return {str(lab): res}
    if isinstance(res, Mapping):
        if not res:
            raise ValueError("res must hold at least one SimResult")
        out: dict[str, SimResult] = {}
        for k, v in res.items():
            if not isinstance(k, str):
                raise TypeError(f"res: labels must be strings, got {type(k).__name__}")
            out[k] = check_instance(f"res[{k!r}]", v, SimResult, "a SimResult")
        return out
    raise TypeError(
        f"res must be a SimResult or a mapping of labels to SimResults, got {type(res).__name__}"
    )


def _positive(name: str, value: Any) -> float:
    v = check_real(name, value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v}")
    return v


def build(
    res: SimResult | Mapping[str, SimResult],
    fps: float = 30.0,
    speed: float = 1.0,
    *,
    params: RobotParams | None = None,
    trail: float = 5.0,
    panel_inches: float = 3.6,
    dpi: int = 72,
) -> RobotAnimation:
    """The animation's figure and frame schedule, at frame 0 (nothing is written).

    Parameters
    ----------
    res : SimResult or mapping of str to SimResult
        One run, or several by label (drawn side by side, sharing one clock).
    fps : float
        Frames per second of the video (> 0).
    speed : float
        Simulated seconds per second of video (> 0): ``speed=4`` plays 40 s in 10 s.
    params : RobotParams, optional
        Geometry to draw (default: each result's ``meta["plant"]``, else ``RobotParams()``).
    trail : float
        Length of the fading trails [s of simulated time] (>= 0).
    panel_inches : float
        Width and height of each panel [in].
    dpi : int
        Pixels per inch: each panel is ``panel_inches * dpi`` pixels wide.

    Returns
    -------
    RobotAnimation
        ``n_frames = floor(duration * fps / speed) + 1`` frames over the longest result.

    Raises
    ------
    TypeError, ValueError
        Arguments of the wrong kind or out of range (the message names them); a result with
        fewer than 2 samples.
    ImportError
        matplotlib is missing (the ``plot`` extra).
    """
    results = _results(res)
    fps_f = _positive("fps", fps)
    speed_f = _positive("speed", speed)
    trail_f = check_real("trail", trail)
    if not (math.isfinite(trail_f) and trail_f >= 0):
        raise ValueError(f"trail must be a finite number >= 0 [s], got {trail_f}")
    inches = _positive("panel_inches", panel_inches)
    dpi_f = _positive("dpi", dpi)
    if params is not None:
        check_instance("params", params, RobotParams, "a RobotParams")
    for lab, r in results.items():
        if len(r) < 2:
            raise ValueError(f"res[{lab!r}] has {len(r)} sample(s); an animation needs 2")
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.collections import LineCollection
        from matplotlib.colors import to_rgb
        from matplotlib.figure import Figure
        from matplotlib.patches import Polygon
    except ImportError:
        raise ImportError("ppr_rs.animation needs matplotlib: pip install 'ppr_rs[plot]'") from None

    t0 = min(float(r.t[0]) for r in results.values())
    t1 = max(float(r.t[-1]) for r in results.values())
    n = math.floor((t1 - t0) * fps_f / speed_f + 1e-9) + 1
    if n > 100_000:
        raise ValueError(f"{n} frames: raise speed or lower fps (at most 100000 frames)")
    times = np.asarray(t0 + np.arange(n) * (speed_f / fps_f), dtype=np.float64)

    fig = Figure(figsize=(inches * len(results), inches), dpi=dpi_f, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(results), squeeze=False)[0]
    # One view for all panels: every base position (actual and desired), widened by the reach.
    every = [(r, _params_of(r, params)) for r in results.values()]
    reach = max(p.l + 0.75 * body_side(p) for _, p in every)
    xy = np.vstack(
        [r.q[:, :2] for r, _ in every] + [r.q_ref[:, :2] for r, _ in every if _has_ref(r)]
    )
    xy = xy[np.all(np.isfinite(xy), axis=1)]
    lo, hi = xy.min(axis=0) - reach, xy.max(axis=0) + reach
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo))
    panels: list[Panel] = []
    for k, (ax, (lab, r)) in enumerate(zip(axes, results.items(), strict=True)):
        p = _params_of(r, params)
        color = _COLORS.get(lab) or _COLORS.get(str(r.meta.get("kind")), _CYCLE[k % len(_CYCLE)])
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_aspect("equal")
        ax.grid(True, alpha=0.3)
        ax.set_xlabel("$x$ [m]", fontsize="small")
        ax.set_ylabel("$y$ [m]", fontsize="small")
        ax.tick_params(labelsize="x-small")
        ax.set_title(lab, fontsize="medium", color=color)
        ghost_body = ghost_arm = None
        if _has_ref(r):
            ghost_body = Polygon(
                np.zeros((4, 2)), closed=True, fill=False, ec="0.45", ls="--", lw=1.0, zorder=4.5
            )
            ax.add_patch(ghost_body)
            (ghost_arm,) = ax.plot([], [], color="0.45", ls="--", lw=1.2, zorder=5.5)
        base_trail = LineCollection([], colors="0.35", linewidths=1.0, zorder=2)
        tip_trail = LineCollection([], colors=color, linewidths=1.2, zorder=2)
        ax.add_collection(base_trail)
        ax.add_collection(tip_trail)
        body = Polygon(np.zeros((4, 2)), closed=True, fc=color, ec="k", alpha=0.35, zorder=3)
        ax.add_patch(body)
        (heading,) = ax.plot([], [], color="k", lw=1.5, zorder=4)
        (spring,) = ax.plot([], [], color="tab:green", lw=1.0, zorder=4)
        (arm,) = ax.plot([], [], color="k", lw=2.0, zorder=5)
        (tip,) = ax.plot([], [], "o", color=color, mec="k", ms=7, zorder=6)
        clock = ax.text(0.03, 0.95, "", transform=ax.transAxes, va="top", fontsize="small")
        panels.append(
            Panel(
                lab,
                r,
                np.array(to_rgb(color)),
                p,
                body_side(p),
                body,
                heading,
                arm,
                tip,
                spring,
                ghost_body,
                ghost_arm,
                tip_trail,
                base_trail,
                clock,
            )
        )
    anim = RobotAnimation(fig=fig, panels=panels, times=times, fps=fps_f, trail=trail_f)
    anim.update(0)
    return anim


def _has_ref(r: SimResult) -> bool:
    return bool(np.all(np.isfinite(r.q_ref)))


# ---------------------------------------------------------------------- writing
def _frames(anim: RobotAnimation) -> Any:
    """Yield each frame as an RGB ``PIL.Image``."""
    from PIL import Image

    canvas: Any = anim.fig.canvas
    for i in range(anim.n_frames):
        anim.update(i)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        yield Image.fromarray(np.ascontiguousarray(rgba[:, :, :3]))


def _write_gif(anim: RobotAnimation, tmp: Path) -> None:
    try:
        from PIL import Image
    except ImportError:
        raise ImportError("a GIF needs Pillow: pip install 'ppr_rs[plot]'") from None
    frames = _frames(anim)
    first = next(frames)
    # One adaptive palette from the first frame for all: small files, no flicker between frames.
    pal = first.quantize(colors=GIF_COLORS, method=Image.Quantize.MEDIANCUT)
    rest = [f.quantize(palette=pal, dither=Image.Dither.NONE) for f in frames]
    pal.save(
        tmp,
        format="GIF",
        save_all=True,
        append_images=rest,
        duration=round(1000.0 / anim.fps),
        loop=0,
        optimize=False,
    )


def _write_mp4(anim: RobotAnimation, tmp: Path) -> None:
    from matplotlib.animation import FFMpegWriter

    writer = FFMpegWriter(
        fps=anim.fps,  # type: ignore[arg-type]
        extra_args=["-f", "mp4"],
    )
    with writer.saving(anim.fig, str(tmp), dpi=anim.fig.dpi):
        for i in range(anim.n_frames):
            anim.update(i)
            writer.grab_frame()


_WRITERS: dict[str, Callable[[RobotAnimation, Path], None]] = {
    ".gif": _write_gif,
    ".mp4": _write_mp4,
}


def animate(
    res: SimResult | Mapping[str, SimResult],
    path: str | os.PathLike[str],
    fps: float = 30.0,
    speed: float = 1.0,
    **options: Any,
) -> Path:
    """Write an animation of the robot: ``.gif`` (Pillow) or ``.mp4`` (needs ``ffmpeg``).

    Parameters
    ----------
    res : SimResult or mapping of str to SimResult
        One run, or several by label, drawn side by side with one clock.
    path : str or path-like
        Target file; its suffix chooses the format. Written atomically: on any failure the
        previous file is kept and nothing half-written is left.
    fps : float
        Frames per second (> 0).
    speed : float
        Simulated seconds per second of video (> 0).
    **options
        ``params``, ``trail``, ``panel_inches``, ``dpi`` of :func:`build`.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    TypeError, ValueError
        Bad arguments (named), a suffix other than ``.gif``/``.mp4``.
    RuntimeError
        ``.mp4`` without ``ffmpeg`` on ``PATH``.
    ImportError
        matplotlib or Pillow is missing (the ``plot`` extra).

    Notes
    -----
    Size: the GIF uses one 64-colour palette, 259 x 259 pixels per panel by default; the
    paper's two-controller 40 s run at ``fps=20, speed=4`` (``ppr-rs paper --animate``, 201
    frames) is about 0.8 MB, at the default ``fps=30`` about 1.1 MB.
    """
    target = Path(check_instance("path", path, (str, os.PathLike), "a file name"))
    suffix = target.suffix.lower()
    if suffix not in _WRITERS:
        raise ValueError(f"path must end in .gif or .mp4, got {target.name!r}")
    if suffix == ".mp4" and shutil.which("ffmpeg") is None:
        raise RuntimeError(
            f"path {target.name!r}: writing MP4 needs ffmpeg on PATH, which is not found; "
            "write a .gif instead (Pillow, no system tools)"
        )
    anim = build(res, fps, speed, **options)
    with atomic_file(target) as tmp:
        _WRITERS[suffix](anim, tmp)
    return target
