"""Mesh files as triangles for the browser view: read by trimesh (COLLADA through pycollada),
one part per colour, thinned by quadric decimation (fast-simplification) to a face budget.

Both are in the ``view`` extra. The parts of a file are cached per file, size and modification
time, so an arm whose links share a mesh (the Panda's two fingers) and its ghost read it once.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..util.errors import InputError

#: Parts this small are never thinned (a decal, a screw head: decimation would only break them).
SMALL_PART = 64


@dataclass(frozen=True)
class Part:
    """Triangles of one colour, in the mesh file's frame (before the visual's scale)."""

    vertices: np.ndarray  # (V, 3) float32, m
    faces: np.ndarray  # (F, 3) uint32
    colour: tuple | None  # RGBA, 0..1; None where the file gives none


def _trimesh():
    try:
        import trimesh
    except ImportError:
        raise InputError("view", "drawing a robot's meshes needs trimesh: pip install 'flexjoint[view]'") from None
    return trimesh


def _colour(mesh) -> tuple | None:
    """The colour of a mesh's material or vertex/face colours; None if its file gives none."""
    visual = mesh.visual
    if getattr(visual, "kind", None) is None:
        return None
    material = getattr(visual, "material", None)
    rgba = getattr(material, "main_color", None) if material is not None else getattr(visual, "main_color", None)
    if rgba is None:
        return None
    return tuple(round(float(c) / 255.0, 4) for c in np.asarray(rgba)[:4])


@functools.lru_cache(maxsize=64)
def _read(path: str, stamp: tuple) -> tuple[Part, ...]:
    trimesh = _trimesh()
    if path.lower().endswith(".dae"):
        try:
            import collada  # noqa: F401  (trimesh reads COLLADA through it)
        except ImportError:
            raise InputError("mesh", f"{path}: COLLADA meshes need pycollada: pip install 'flexjoint[view]'") from None
    try:
        scene = trimesh.load(path, force="scene")
    except Exception as exc:  # trimesh raises what its loaders raise: say which file, and why
        raise InputError("mesh", f"{path}: cannot be read as a mesh ({type(exc).__name__}: {exc})") from None
    by_colour: dict[tuple, list] = {}
    for node in scene.graph.nodes_geometry:
        transform, name = scene.graph[node]
        mesh = scene.geometry[name]
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            continue  # points and lines of a mesh file are not surfaces
        placed = mesh.copy()
        placed.apply_transform(transform)
        by_colour.setdefault(_colour(mesh), []).append(placed)
    parts = []
    for colour, meshes in by_colour.items():
        merged = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        merged = trimesh.Trimesh(merged.vertices, merged.faces, process=True)  # shared corners merged
        parts.append(Part(np.asarray(merged.vertices, dtype=np.float32), np.asarray(merged.faces, dtype=np.uint32),
                          colour))
    if not parts:
        raise InputError("mesh", f"{path}: has no triangles")
    return tuple(parts)


def read_mesh(path: Path) -> tuple[Part, ...]:
    """The triangles of a mesh file (STL, OBJ, COLLADA, PLY, glTF, ...), one part per colour."""
    stat = Path(path).stat()
    return _read(str(path), (stat.st_mtime_ns, stat.st_size))


def decimate(part: Part, faces: int) -> Part:
    """``part`` with at most about ``faces`` triangles (quadric decimation); unchanged if it has
    fewer."""
    if len(part.faces) <= faces:
        return part
    trimesh = _trimesh()
    mesh = trimesh.Trimesh(part.vertices, part.faces, process=False)
    try:
        thin = mesh.simplify_quadric_decimation(face_count=max(int(faces), 4))
    except ImportError:
        raise InputError("--max-faces", "thinning meshes needs fast-simplification: pip install 'flexjoint[view]'"
                         ) from None
    return Part(np.asarray(thin.vertices, dtype=np.float32), np.asarray(thin.faces, dtype=np.uint32), part.colour)


def budget(parts: list[Part], max_faces: int | None) -> list[Part]:
    """Every part thinned by one ratio, so that all of them hold about ``max_faces`` triangles
    at most (None: as they are)."""
    total = sum(len(p.faces) for p in parts)
    if max_faces is None or total <= max_faces:
        return list(parts)
    ratio = max_faces / total
    return [decimate(p, max(SMALL_PART, int(np.ceil(len(p.faces) * ratio)))) for p in parts]
