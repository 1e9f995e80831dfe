"""Run folders written by the tests (as another program would: scenario.toml and
timeseries.csv), and a reader of the recording a view page carries (viser's embed format)."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np

from flexjoint import load_scenario
from flexjoint.scenario.schema import dump_scenario


def write_run_folder(folder: Path, scenario: str, t: np.ndarray, q: np.ndarray, q_ref: np.ndarray) -> Path:
    """A run folder of ``scenario`` with the motion (t, q, q_ref), in the columns of
    ``flexjoint run``."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scenario.toml").write_text(dump_scenario(load_scenario(scenario)))
    n = q.shape[1]
    head = ["t"] + [f"q_ref_{j + 1}" for j in range(n)] + [f"q_{j + 1}" for j in range(n)]
    np.savetxt(folder / "timeseries.csv", np.column_stack((t, q_ref, q)), delimiter=",", header=",".join(head),
               comments="", fmt="%.17g")
    return folder


def smooth_move(q0, q1, t: np.ndarray, lag: float = 0.0) -> np.ndarray:
    """A rest-to-rest cubic from q0 to q1 over t[0]..t[-1], delayed by ``lag`` s."""
    s = np.clip((t - lag - t[0]) / (t[-1] - t[0]), 0.0, 1.0)
    return np.asarray(q0) + np.outer(s * s * (3 - 2 * s), np.asarray(q1) - np.asarray(q0))


def recording(html: str) -> dict:
    """The recording inside a page: ``durationSeconds``, ``messages`` [(time, message)],
    ``binaryBufferLengths`` (viser's embed data: base64 of a size header and zstd of a msgpack
    header, the msgpack and the binary buffers)."""
    import msgspec
    import zstandard

    data = base64.b64decode(re.search(r'window\.__VISER_EMBED_DATA__="([^"]+)"', html).group(1))
    size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=size)
    head = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8:8 + head])


def poses_at(rec: dict, time: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(position, wxyz) of every node as the player has them at ``time``."""
    position: dict[str, np.ndarray] = {}
    wxyz: dict[str, np.ndarray] = {}
    for when, message in rec["messages"]:
        if when > time + 1e-12:
            break
        if message["type"] == "SetPositionMessage":
            position[message["name"]] = np.array(message["position"])
        elif message["type"] == "SetOrientationMessage":
            wxyz[message["name"]] = np.array(message["wxyz"])
    return {name: (position.get(name, np.zeros(3)), wxyz.get(name, np.array([1.0, 0, 0, 0])))
            for name in set(position) | set(wxyz)}


def rotation(wxyz: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = wxyz / np.linalg.norm(wxyz)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
