"""Animations of a run: the arm's links drawn from its kinematics over time in 3D, the reference
pose as a ghost (``flexjoint animate RUN_DIR``, ``result.animate(path)``).

Headless: the figure is on matplotlib's Agg canvas, never pyplot. GIF through Pillow (a
matplotlib dependency); MP4 through ffmpeg, found on the PATH or from the ``imageio-ffmpeg``
package.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..util.errors import InputError
from ..model.kinematics import frames

#: Most frames drawn: a longer run is sampled (the time label keeps the real time).
MAX_FRAMES = 600


def _ffmpeg() -> str | None:
    found = shutil.which("ffmpeg")
    if found:
        return found
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg.get_ffmpeg_exe()


def joint_positions(rigid, q: np.ndarray) -> np.ndarray:
    """Origins of frames 0..n (the joints and the end effector) for each row of ``q``: (N, n+1, 3)."""
    return np.array([frames(rigid, row)[:, :3, 3] for row in np.atleast_2d(q)])


def animate(t: np.ndarray, q: np.ndarray, q_ref: np.ndarray, rigid, path: str | Path, fps: int = 20,
            speed: float = 1.0, title: str = "") -> Path:
    """Write an animation of link angles ``q`` (N, n) over times ``t`` to ``path`` (.gif or .mp4).

    Parameters
    ----------
    t, q, q_ref : ndarray
        Sample times (s) and the link angles and reference angles at them (rad).
    rigid : RigidArm
        The arm whose kinematics place the links.
    path : str or Path
        ``.gif`` (Pillow) or ``.mp4`` (ffmpeg).
    fps : int
        Frames per second of the file.
    speed : float
        Simulated seconds per second of animation (1: real time).
    title : str

    Returns
    -------
    Path
    """
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise InputError("--out", f"{path.name}: give a .gif or .mp4 file")
    if not (isinstance(fps, int) and 1 <= fps <= 120):
        raise InputError("--fps", f"must be a whole number of frames per second in 1..120, got {fps}")
    if not (np.isfinite(speed) and speed > 0):
        raise InputError("--speed", f"must be > 0 simulated seconds per second, got {speed}")
    ffmpeg = _ffmpeg() if suffix == ".mp4" else None
    if suffix == ".mp4" and ffmpeg is None:
        raise InputError("--out", "an .mp4 needs ffmpeg: install it, or pip install imageio-ffmpeg; or write a .gif")
    t = np.asarray(t, dtype=float)
    count = int(min(MAX_FRAMES, max(2, np.floor((t[-1] - t[0]) / speed * fps) + 1)))
    times = np.linspace(t[0], t[-1], count)
    rows = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    arm_xyz = joint_positions(rigid, np.asarray(q)[rows])
    ref_xyz = joint_positions(rigid, np.asarray(q_ref)[rows])
    every = np.concatenate((arm_xyz.reshape(-1, 3), ref_xyz.reshape(-1, 3)))
    centre = 0.5 * (every.max(axis=0) + every.min(axis=0))
    half = 0.55 * max(float(np.ptp(every, axis=0).max()), 1e-3)

    fig = Figure(figsize=(5.6, 5.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    ax.set_box_aspect((1, 1, 1))  # a fixed, equal aspect: lengths look like lengths
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)
    ax.set(xlabel="x (m)", ylabel="y (m)", zlabel="z (m)")
    ax.set_title(title or "flexjoint run", fontsize=10)
    ghost, = ax.plot([], [], [], "--o", color="0.6", lw=2, ms=3, alpha=0.6, label="reference pose")
    body, = ax.plot([], [], [], "-o", color="tab:blue", lw=3, ms=5, label="arm")
    ax.legend(loc="upper left", fontsize=8)
    clock = ax.text2D(0.98, 0.95, "", transform=ax.transAxes, ha="right", fontsize=9)

    def draw(k):
        for line, xyz in ((ghost, ref_xyz[k]), (body, arm_xyz[k])):
            line.set_data(xyz[:, 0], xyz[:, 1])
            line.set_3d_properties(xyz[:, 2])
        clock.set_text(f"t = {times[k]:.2f} s")
        return ghost, body, clock

    anim = FuncAnimation(fig, draw, frames=count, interval=1000 / fps, blit=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        writer = PillowWriter(fps=fps)
    else:
        import matplotlib

        matplotlib.rcParams["animation.ffmpeg_path"] = ffmpeg
        writer = FFMpegWriter(fps=fps)
    anim.save(path, writer=writer, dpi=80)
    return path
