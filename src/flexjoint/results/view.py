"""The arm in the browser: a run as one self-contained HTML page (``flexjoint view RUN_DIR``,
``result.view()``).

The page is viser's single-file client with the run recorded into it (viser's scene
serializer): the arm drawn by :mod:`flexjoint.results.visuals` (a robot file's meshes, or link cylinders
and joint axes), posed at each frame by flexjoint's kinematics, the reference pose as a
translucent ghost, and viser's player (play/pause, a time slider in simulated seconds, speeds
0.5x-8x). It opens from disk without a server; in Jupyter it shows inline.

viser (the ``view`` extra) builds the page through a ``ViserServer`` bound to a free loopback
port for the duration of the call; no browser connects to it.
"""

from __future__ import annotations

import contextlib
import html as html_lib
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..util.errors import InputError
from .visuals import BASE, Drawing, Visual, link_frames, reach, robot_figure, stick_figure

#: Most frames recorded: a longer run is recorded at a lower frame rate (times stay true).
MAX_FRAMES = 1800
#: Triangles kept of all of a robot's meshes together (0 or None: every triangle).
MAX_FACES = 60_000
GHOST_COLOUR = (0.20, 0.70, 0.35)
GHOST_OPACITY = 0.4
DEFAULT_COLOUR = (0.75, 0.75, 0.75, 1.0)
#: Height of the inline view in Jupyter, px.
INLINE_HEIGHT = 520


def require_viser():
    """The viser module, or an InputError naming the extra that installs it."""
    try:
        import viser
    except ImportError:
        raise InputError("view", "the browser view needs viser: pip install 'flexjoint[view]'") from None
    return viser


@dataclass(frozen=True)
class ArmView:
    """A recorded run as one HTML page: shown inline in Jupyter, written by :meth:`save`.

    Attributes
    ----------
    html : str
        The self-contained page.
    title : str
    frames : int
        Poses recorded.
    faces : int
        Triangles of the arm's meshes (each drawn twice: the arm and its ghost).
    """

    html: str
    title: str
    frames: int
    faces: int

    def save(self, path: str | Path) -> Path:
        """Write the page to ``path`` (``.html``); returns the path."""
        from ..util.atomic import write_text_atomic

        path = html_path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, self.html)
        return path

    def _repr_html_(self) -> str:
        return (f'<iframe srcdoc="{html_lib.escape(self.html, quote=True)}" width="100%" '
                f'height="{INLINE_HEIGHT}" style="border:1px solid #ddd"></iframe>')

    def __repr__(self) -> str:
        return f"<ArmView {self.title!r}: {self.frames} frames, {len(self.html) / 1e6:.1f} MB>"


def html_path(path: str | Path) -> Path:
    """``path``, checked to name an .html file."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise InputError("--out", f"{path.name}: give an .html file")
    return path


def drawing(rigid, robot_file: str | None = None, sticks: bool = False) -> Drawing:
    """How the view draws ``rigid``: the visuals of ``robot_file`` (the URDF it was loaded
    from), or a stick figure (``sticks``, or no file)."""
    if robot_file is None or sticks:
        note = "" if robot_file is None or not sticks else "stick figure (--sticks)"
        return stick_figure(rigid, note=note)
    return robot_figure(robot_file, rigid)


def _pose_args(t: np.ndarray) -> dict:
    viser = require_viser()
    return {"wxyz": viser.transforms.SO3.from_matrix(t[:3, :3]).wxyz, "position": t[:3, 3]}


def _rgb(colour) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in colour[:3])


def _add_visual(scene, name: str, v: Visual, parts, ghost: bool) -> None:
    """One visual on the scene, under its body's frame node."""
    pose = _pose_args(v.pose)
    base = v.colour or DEFAULT_COLOUR
    opacity = GHOST_OPACITY if ghost else (base[3] if base[3] < 1.0 else None)
    # The ghost shows its back faces only: where it coincides with the arm (good tracking) they
    # lie behind the arm's surface instead of fighting it for the same depth.
    style = dict(opacity=opacity, cast_shadow=not ghost, receive_shadow=not ghost, side="back" if ghost else "front")
    if v.shape == "mesh":
        for j, part in enumerate(parts):
            colour = _rgb(GHOST_COLOUR) if ghost else _rgb(part.colour or base)
            scene.add_mesh_simple(f"{name}_{j}", part.vertices, part.faces, color=colour, scale=tuple(v.size),
                                  **style, **pose)
        return
    colour = _rgb(GHOST_COLOUR) if ghost else _rgb(base)
    if v.shape == "box":
        scene.add_box(name, dimensions=tuple(v.size), color=colour, **style, **pose)
    elif v.shape == "cylinder":
        scene.add_cylinder(name, radius=v.size[0], height=v.size[1], color=colour, **style, **pose)
    else:
        scene.add_icosphere(name, radius=v.size[0], color=colour, subdivisions=3, **style, **pose)


def _mesh_parts(fig: Drawing, max_faces: int | None) -> tuple[dict[int, list], int]:
    """The triangles of every mesh visual (by index), thinned together to ``max_faces``."""
    from .meshes import budget, read_mesh

    read = {i: list(read_mesh(v.file)) for i, v in enumerate(fig.visuals) if v.shape == "mesh"}
    flat = [p for parts in read.values() for p in parts]
    thin = iter(budget(flat, max_faces or None))
    out = {i: [next(thin) for _ in parts] for i, parts in read.items()}
    return out, sum(len(p.faces) for parts in out.values() for p in parts)


def _frames(t: np.ndarray, fps: int) -> tuple[np.ndarray, np.ndarray]:
    """Recorded times (fps per simulated second, both ends, at most MAX_FRAMES) and the rows of
    ``t`` nearest them."""
    span = float(t[-1] - t[0])
    count = int(min(MAX_FRAMES, max(2, np.floor(span * fps) + 1))) if span > 0 else 1
    times = np.linspace(t[0], t[-1], count)
    rows = np.clip(np.searchsorted(t, times), 0, t.size - 1)
    return times, rows


def _caption(title: str, lines: list[str]) -> str:
    body = "<br>".join(html_lib.escape(s) for s in lines)
    return ('<div id="flexjoint-caption" style="position:fixed;bottom:52px;left:12px;z-index:5;max-width:30em;'
            'font:13px/1.4 system-ui,sans-serif;color:#222;background:rgba(255,255,255,.88);padding:6px 10px;'
            f'border-radius:6px;pointer-events:none"><b>{html_lib.escape(title)}</b><br>{body}</div>')


def view(t: np.ndarray, q: np.ndarray, q_ref: np.ndarray, rigid, *, robot_file: str | None = None,
         title: str = "", fps: int = 30, sticks: bool = False, max_faces: int | None = MAX_FACES) -> ArmView:
    """Record link angles ``q`` (N, n) over times ``t`` into a page, ``q_ref`` as the ghost.

    Parameters
    ----------
    t, q, q_ref : ndarray
        Sample times (s), link angles and reference angles (rad).
    rigid : RigidArm
        The simulated arm; its kinematics (:func:`flexjoint.model.kinematics.frames`) pose every frame.
    robot_file : str, optional
        The URDF ``rigid`` was loaded from (``example-robot-data:<path>`` or a path): its
        meshes are drawn. None: a stick figure.
    title : str
    fps : int
        Poses recorded per simulated second (fewer if the run would exceed MAX_FRAMES).
    sticks : bool
        Draw the stick figure even for a robot file.
    max_faces : int or None
        Triangles kept of all meshes together (quadric decimation); 0 or None keeps all.

    Returns
    -------
    ArmView
    """
    viser = require_viser()
    if not (isinstance(fps, (int, np.integer)) and 1 <= fps <= 120):
        raise InputError("--fps", f"must be a whole number of frames per simulated second in 1..120, got {fps}")
    if max_faces is not None and not (isinstance(max_faces, (int, np.integer)) and max_faces >= 0):
        raise InputError("--max-faces", f"must be a whole number of triangles >= 0 (0: keep all), got {max_faces}")
    t, q, q_ref = (np.asarray(a, dtype=float) for a in (t, q, q_ref))
    n = rigid.n
    if q.ndim != 2 or q.shape[1] != n or q_ref.shape != q.shape or t.shape != (q.shape[0],) or not t.size:
        raise InputError("view", f"needs t (N,), q and q_ref (N, {n}); got {t.shape}, {q.shape}, {q_ref.shape}")
    lines = ["solid: the arm, q · green ghost: the reference pose, q_ref"]
    finite = np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(q_ref), axis=1) & np.isfinite(t)
    if not finite.all():
        stop = int(np.argmin(finite))
        if stop == 0:
            raise InputError("view", "the run has no finite sample to draw")
        lines.append(f"the run turns non-finite at t = {t[stop]:.4g} s: shown up to there")
        t, q, q_ref = t[:stop], q[:stop], q_ref[:stop]
    fig = drawing(rigid, robot_file, sticks)
    parts, faces = _mesh_parts(fig, max_faces)
    times, rows = _frames(t, fps)
    arm, ghost = link_frames(rigid, q[rows]), link_frames(rigid, q_ref[rows])
    html = _record(viser, fig, parts, times, arm, ghost)
    if fig.note:
        lines.append(fig.note)
    lines.append(f"t = {times[0]:.3g} to {times[-1]:.3g} s, simulated (slider below; space: play/pause)"
                 + (f"; the slider counts from {times[0]:.3g} s" if times[0] != 0 else ""))
    title = title or rigid.name
    html = html.replace("<title>Viser</title>", f"<title>{html_lib.escape(title)} · flexjoint</title>", 1)
    cut = html.rindex("</body>")
    html = html[:cut] + _caption(title, lines) + html[cut:]
    return ArmView(html, title, len(times), faces)


def _record(viser, fig: Drawing, parts: dict, times: np.ndarray, arm: np.ndarray, ghost: np.ndarray) -> str:
    """The page: the scene, then one pose per link and layer per recorded time."""
    world = fig.world
    g = world[:3, :3] @ fig.rigid.gravity
    up = -g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else world[:3, 2]
    with contextlib.redirect_stdout(io.StringIO()):  # viser prints its server's address
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        scene = server.scene
        scene.set_up_direction(tuple(up))
        _lights(scene, up)
        size = max(reach(fig.rigid), 0.2)
        grid = np.eye(4)
        grid[:3, :3] = _basis(up)
        scene.add_grid("/grid", width=2.5 * size, height=2.5 * size, cell_size=0.1 if size < 3 else 0.5,
                       section_size=0.5 if size < 3 else 2.5, **_pose_args(grid))
        nodes = {}
        for layer in ("arm", "ghost"):
            scene.add_frame(f"/{layer}", show_axes=False, **_pose_args(world))
            nodes[layer] = [scene.add_frame(f"/{layer}/link{k + 1}", show_axes=False) for k in range(fig.rigid.n)]
            for i, v in enumerate(fig.visuals):
                if v.body == BASE and layer == "ghost":
                    continue  # the base does not move: one copy
                parent = f"/{layer}/base" if v.body == BASE else f"/{layer}/link{v.body + 1}"
                _add_visual(scene, f"{parent}/v{i}", v, parts.get(i, ()), ghost=layer == "ghost")
        _camera(server, world, np.concatenate((arm, ghost), axis=1), up)
        recorder = server.get_scene_serializer()
        rot = {layer: viser.transforms.SO3.from_matrix(poses[..., :3, :3]).wxyz
               for layer, poses in (("arm", arm), ("ghost", ghost))}
        for f in range(len(times)):
            if f:
                recorder.insert_sleep(float(times[f] - times[f - 1]))
            for layer, poses in (("arm", arm), ("ghost", ghost)):
                for k, node in enumerate(nodes[layer]):
                    node.wxyz = rot[layer][f, k]
                    node.position = poses[f, k, :3, 3]
        return recorder.as_html()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()


def _lights(scene, up: np.ndarray) -> None:
    """Sky and sun instead of viser's image-based lighting, whose set-up takes a software
    renderer (a VM, a remote desktop, headless Chromium) some 10 s before the first frame."""
    scene.configure_environment_map(None)
    scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255), ground_color=(120, 120, 130),
                               intensity=2.2)
    sun = _basis(up) @ np.array([1.5, -2.0, 3.0])
    scene.add_light_directional("/lights/sun", intensity=1.6, position=tuple(sun))


def _basis(up: np.ndarray) -> np.ndarray:
    """A rotation whose z axis is ``up`` (x kept as close to world x as it can be)."""
    x = np.eye(3)[0] - up * up[0]
    if np.linalg.norm(x) < 1e-6:
        x = np.eye(3)[1] - up * up[1]
    x /= np.linalg.norm(x)
    return np.column_stack((x, np.cross(up, x), up))


def _camera(server, world: np.ndarray, poses: np.ndarray, up: np.ndarray) -> None:
    """Look at every pose of the run from the front right, above, far enough to see them all."""
    origins = poses[..., :3, 3].reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]
    points = np.vstack((origins, world[:3, 3]))
    centre = 0.5 * (points.max(axis=0) + points.min(axis=0))
    radius = max(float(np.linalg.norm(points - centre, axis=1).max()), 0.1)
    basis = _basis(up)
    direction = basis @ np.array([1.0, -1.5, 0.9])
    direction /= np.linalg.norm(direction)
    fov = np.deg2rad(50.0)
    camera = server.initial_camera
    camera.fov = fov
    camera.look_at = tuple(centre)
    camera.position = tuple(centre + direction * 1.25 * radius / np.sin(fov / 2))
    camera.up = tuple(up)
