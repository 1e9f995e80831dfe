"""The one layout that turns parameter names into places in the flat parameter array ``pf``.

Every piece of a closed loop hands the engine named arrays (``"part1.gamma"``, ``"plant.drive.K"``,
``"reference.duration"``). :class:`Layout` gives each name an offset and a shape, once per
structure; :meth:`Layout.pack` writes a run's values there, and :meth:`Layout.traced` gives a law
the traced loads of a block. No other code knows an offset.
"""

from __future__ import annotations

import math

import numpy as np

from .trace import Traced, traced_array


class Layout:
    """Named blocks of ``pf``, in the order they were added."""

    def __init__(self) -> None:
        self.blocks: dict[str, tuple[int, tuple[int, ...]]] = {}
        self.size = 0

    def add(self, name: str, shape: tuple[int, ...]) -> int:
        """Reserve ``name`` with ``shape``; returns its offset (an existing name keeps its place)."""
        shape = tuple(int(s) for s in shape)
        if name in self.blocks:
            if self.blocks[name][1] != shape:
                raise ValueError(f"parameter block {name!r} has shape {self.blocks[name][1]}, not {shape}")
            return self.blocks[name][0]
        offset = self.size
        self.blocks[name] = (offset, shape)
        self.size += math.prod(shape)
        return offset

    def offset(self, name: str) -> int:
        return self.blocks[name][0]

    def signature(self) -> tuple:
        """What the generated code depends on: names and shapes in order."""
        return tuple((name, shape) for name, (_, shape) in self.blocks.items())

    def pack(self, values: dict[str, np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
        """A run's ``pf``: every block's value at its offset."""
        pf = np.zeros(self.size) if out is None else out
        for name, (offset, shape) in self.blocks.items():
            v = np.asarray(values[name], dtype=float)
            pf[offset:offset + math.prod(shape)] = np.broadcast_to(v, shape).ravel()
        return pf

    def traced(self, name: str) -> Traced:
        """The traced loads ``pf[k]`` of a block, in its shape (hoistable: parameters only)."""
        offset, shape = self.blocks[name]
        count = math.prod(shape)
        arr = traced_array([f"pf[{offset + i}]" for i in range(count)], param=True)
        return arr.reshape(shape) if shape else arr[0]
