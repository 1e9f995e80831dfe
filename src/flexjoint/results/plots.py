"""Figures from results. Every function takes ``ax=None`` and returns the axes; none calls
``show()``.

With ``ax=None`` the plot functions open a pyplot figure (so ``plt.show()`` shows it);
:func:`run_figures` draws on off-screen Agg figures instead (no pyplot state, no GUI backend,
whatever backend the user has chosen). matplotlib is imported on first use.
"""

from __future__ import annotations

import numpy as np

from ..control.fuzzy import RULES

#: Lines with more samples than this are drawn from a min/max envelope of this many buckets.
MAX_POINTS = 2000
#: Size (inches) and fixed margins of a single-axes figure.
FIGSIZE = (7, 3.6)
MARGINS = dict(left=0.14, right=0.98, bottom=0.14, top=0.9)
DPI = 110


def thin(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced for drawing: each of at most ``max_points // 2`` equal buckets keeps its
    minimum and its maximum in time order, so peaks and spikes survive while a 20 s run at
    dt = 2.5e-4 draws in a fraction of the time. Short series are returned as they are.

    ``y`` may also be 2-D, ``(samples, lines)``: then ``t`` and ``y`` come back 2-D, column ``k``
    the envelope of line ``k`` (``ax.plot`` draws one line per column)."""
    t, y = np.asarray(t), np.asarray(y)
    buckets = max_points // 2
    size = t.size
    if size <= max_points or buckets < 1:
        return t, y
    width = -(-size // buckets)  # ceil: buckets of ``width`` samples, the last one padded
    count = -(-size // width)
    lines = y.reshape(size, -1)
    pad = count * width - size
    if pad:  # repeat the last sample: it is a real value, and argmin/argmax prefer the first hit
        lines = np.concatenate((lines, np.repeat(lines[-1:], pad, axis=0)))
    blocks = lines.reshape(count, width, -1)
    base = (np.arange(count) * width)[:, None]
    lo = np.minimum(base + blocks.argmin(axis=1), size - 1)  # (count, lines)
    hi = np.minimum(base + blocks.argmax(axis=1), size - 1)
    idx = np.stack((np.minimum(lo, hi), np.maximum(lo, hi)), axis=1).reshape(2 * count, -1)
    if y.ndim == 1:
        idx = idx[:, 0]
        return t[idx], y[idx]
    return t[idx], np.take_along_axis(lines[:size], idx, axis=0)


def _axes(ax):
    if ax is None:  # fixed margins: a third cheaper to draw than a layout engine, same look
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=FIGSIZE)
        fig.subplots_adjust(**MARGINS)
    return ax


def _agg_axes():
    """A single-axes figure on matplotlib's Agg canvas, outside pyplot (nothing to close)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(**MARGINS)
    return fig.add_subplot()


def _legend(ax, ncol: int, fontsize: float = 8) -> None:
    """The legend in a band of its own above the data: the y range grows by the band's height, so
    no curve runs under the legend."""
    labels = len(ax.get_legend_handles_labels()[1])
    rows = -(-labels // ncol)
    lo, hi = ax.get_ylim()
    band = 0.075 * rows * fontsize / 8 + 0.04
    ax.set_ylim(lo, hi + (hi - lo) * band / (1.0 - band))
    ax.legend(fontsize=fontsize, ncol=ncol, loc="upper left", framealpha=0.9)


def _mark_divergence(ax, result) -> None:
    if result.diverged:
        ax.axvline(result.t[-1], color="crimson", ls="--", lw=1)
        ax.text(result.t[-1], 0.98, f"{result.status.split(' (')[0]} ", color="crimson", va="top", ha="right",
                transform=ax.get_xaxis_transform(), fontsize=8)


def plot_reference(result, ax=None, title: str | None = None):
    """Desired joint angles q_ref(t) (the paper's Fig. 3)."""
    ax = _axes(ax)
    for j in range(result.n):
        ax.plot(*thin(result.t, result.q_ref[:, j]), lw=1.6 - 0.3 * j, label=f"joint {j + 1}")
    ax.set(xlabel="time (s)", ylabel="q_ref (rad)", title=title or "Desired trajectory")
    _legend(ax, ncol=min(result.n, 7))
    ax.grid(alpha=0.3)
    return ax


def _plot_joints(result, values, ax, ylabel: str, title: str, label: str):
    ax = _axes(ax)
    for j in range(result.n):
        ax.plot(*thin(result.t, values[:, j]), lw=1, label=f"{label}{j + 1}")
    ax.set(xlabel="time (s)", ylabel=ylabel, title=title)
    _legend(ax, ncol=min(result.n, 7))
    ax.grid(alpha=0.3)
    _mark_divergence(ax, result)
    return ax


def plot_errors(result, ax=None, title: str | None = None):
    """Tracking errors e = q_ref - q per joint (the paper's Fig. 4 and 7)."""
    ax = _plot_joints(result, result.e, ax, "e (rad)", title or "Tracking error", "e")
    ax.ticklabel_format(axis="y", style="sci", scilimits=(-3, 3))
    return ax


def plot_torques(result, ax=None, title: str | None = None):
    """Motor torques tau_m per joint (the paper's Fig. 5 and 8; km i for an electric drive)."""
    return _plot_joints(result, result.motor_torque, ax, "tau_m (N m)", title or "Motor torque", "motor ")


def plot_deflections(result, ax=None, title: str | None = None):
    """Joint deflections r theta - q per joint, rad (the springs' stretch, eq. (4))."""
    r = np.asarray(result.meta["r"])
    return _plot_joints(result, r * result.theta - result.q, ax, "r theta - q (rad)", title or "Joint deflection",
                        "joint ")


def plot_voltages(result, ax=None, title: str | None = None):
    """Motor voltages v per joint (an electric drive's input)."""
    return _plot_joints(result, result.voltage, ax, "v (V)", title or "Motor voltage", "motor ")


def plot_currents(result, ax=None, title: str | None = None):
    """Armature currents i per joint (an electric drive)."""
    return _plot_joints(result, result.current, ax, "i (A)", title or "Armature current", "motor ")


def _symbol(key: str) -> str:
    return {"f_hat": "f̂", "y_hat": "ŷ"}.get(key, key)


def plot_weights(result, key: str, joint: int, ax=None, title: str | None = None):
    """The nine adaptive weights ``key`` ("f_hat" or "y_hat") of one joint (0-based) over time
    (the paper's Fig. 6 and 9). Rules are labelled in Table 1 order."""
    ax = _axes(ax)
    w = result.weights[key][:, joint, :]
    rules = w.shape[1] == len(RULES)
    for l in range(w.shape[1]):
        ax.plot(*thin(result.t, w[:, l]), lw=1, label=f"{l + 1} ({RULES[l][0]},{RULES[l][1]})" if rules else f"{l + 1}",
                ls="-" if l < 5 else "--")
    sym = _symbol(key)
    unit = " (N m)" if key in ("f_hat", "y_hat") else ""
    ax.set(xlabel="time (s)", ylabel=f"{sym}{unit}", title=title or f"Controller state {sym}, joint {joint + 1}")
    _legend(ax, ncol=5, fontsize=7)
    ax.grid(alpha=0.3)
    _mark_divergence(ax, result)
    return ax


def save(ax, path) -> None:
    """Write the axes' figure to ``path`` and close it (if pyplot holds it)."""
    fig = ax.figure
    fig.savefig(path, dpi=DPI)
    if getattr(fig.canvas, "manager", None) is not None:  # a pyplot figure
        import matplotlib.pyplot as plt

        plt.close(fig)


def _blank(ax):
    """``ax`` emptied for the next figure of :func:`run_figures`: its lines, texts, patches and
    legend removed, its data limits, colour cycle and tick formatters reset. Drawing on it gives
    the same pixels as on a new figure, without re-creating the figure, the axes and their ticks
    (about a quarter of the drawing time)."""
    from matplotlib.ticker import ScalarFormatter

    for artist in (*ax.lines, *ax.texts, *ax.patches, *ax.collections, *ax.images):
        artist.remove()
    if ax.legend_ is not None:
        ax.legend_.remove()
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.yaxis.set_major_formatter(ScalarFormatter())
    ax.set_prop_cycle(None)
    ax.set_autoscale_on(True)  # a legend band set the y limits of the figure before
    ax.relim()
    ax.autoscale_view()
    return ax


def run_figures(result, folder) -> list:
    """The standard figures of one run, written to ``folder``; returns their paths.

    All are drawn, one after the other, on one off-screen Agg axes (see :func:`_blank`); every
    line is thinned to :data:`MAX_POINTS` points (:func:`thin`)."""
    from pathlib import Path

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    name = result.meta.get("scenario", "run")
    ax = _agg_axes()
    draws = [("reference", lambda a: plot_reference(result, ax=a, title=f"Desired trajectory — {name}")),
             ("tracking_error", lambda a: plot_errors(result, ax=a, title=f"Tracking error — {name}")),
             ("motor_torque", lambda a: plot_torques(result, ax=a, title=f"Motor torque — {name}")),
             ("joint_deflection", lambda a: plot_deflections(result, ax=a, title=f"Joint deflection — {name}"))]
    if result.electric:
        draws += [("motor_voltage", lambda a: plot_voltages(result, ax=a, title=f"Motor voltage — {name}")),
                  ("motor_current", lambda a: plot_currents(result, ax=a, title=f"Armature current — {name}"))]
    draws += [(f"{key}_joint{j + 1}", lambda a, key=key, j=j: plot_weights(
        result, key, j, ax=a, title=f"Controller state {_symbol(key)}, joint {j + 1} — {name}"))
              for key in result.weights for j in range(result.n)]
    paths = []
    for i, (stem, draw) in enumerate(draws):
        p = folder / f"{stem}.png"
        save(draw(_blank(ax) if i else ax), p)
        paths.append(p)
    return paths


#: The default title of each kind.
TITLES = {"reference": "Desired trajectory", "errors": "Tracking error", "torques": "Motor torque",
          "deflections": "Joint deflection", "voltages": "Motor voltage", "currents": "Armature current"}
#: ``result.plot(kind)``: the figure functions by kind (the CLI's figures use the same ones).
KINDS = {"reference": plot_reference, "errors": plot_errors, "torques": plot_torques,
         "deflections": plot_deflections, "voltages": plot_voltages, "currents": plot_currents}


def plot(result, kind: str = "errors", joint: int | None = None, ax=None, title: str | None = None):
    """The figure of one ``kind`` of a result (see :meth:`flexjoint.results.response.SimulationResult.plot`):
    one of :data:`KINDS`, ``"weights"`` (the controller's first state) or a state's name, with
    ``joint`` 1-based. The title names the run's scenario unless ``title`` is given. Returns the
    matplotlib Figure."""
    from ..util.errors import InputError

    name = result.meta.get("scenario")

    if kind == "weights" or kind in result.weights:
        key = kind if kind in result.weights else next(iter(result.weights), None)
        if key is None:
            raise InputError("kind", "this run's controller has no state to plot")
        j = 1 if joint is None else int(joint)
        if not 1 <= j <= result.n:
            raise InputError("joint", f"must be 1..{result.n}, got {joint}")
        if title is None and name:
            title = f"Controller state {_symbol(key)}, joint {j} — {name}"
        return plot_weights(result, key, j - 1, ax=ax, title=title).figure
    if kind not in KINDS:
        raise InputError("kind", f"unknown plot {kind!r}; choose one of {', '.join([*KINDS, 'weights', *result.weights])}")
    if kind in ("voltages", "currents") and not result.electric:
        raise InputError("kind", f"{kind} needs an electric drive (drive.R, L, kb, km)")
    if title is None and name:
        title = f"{TITLES[kind]} — {name}"
    return KINDS[kind](result, ax=ax, title=title).figure
