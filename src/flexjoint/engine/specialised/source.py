"""The text of a generated module: hoisted parameters, the scalar right-hand side, the loop
templates of :mod:`flexjoint.engine.fused`, and for specialised code the lane forms."""

from __future__ import annotations

import inspect
import re

from .. import fused
from .lanes import Layout, driver, function, record, vector_exp


def _indent(lines: list[str], depth: int = 1) -> list[str]:
    return ["    " * depth + line for line in lines] or ["    " * depth + "pass"]


def _templates() -> list[str]:
    out = []
    for name in fused.TEMPLATES:
        text = inspect.getsource(getattr(fused, name))
        parallel = "prange(" in text
        out.append(f'@njit(cache=True, {"parallel=True, " if parallel else ""}error_model="numpy")')
        out += text.rstrip().splitlines() + ["", ""]
    return out


def source(st: dict, description: str, stamp: str) -> str:
    """The Python source of the module of statements ``st`` (:func:`.assemble.statements`);
    ``description`` and ``stamp`` (the hash of the flexjoint sources) go into its docstring."""
    n, general = st["n"], st["general"]
    # the lanes' exp in all generated code: a run alone equals its batch row (C runs every batch
    # in lanes), and the numba and C forms give the same bits
    st = {**st, **{k: vector_exp(st[k]) for k in ("state", "ctrl", "given", "out", "plant")}}
    head = [
        '"""flexjoint generated closed loop (flexjoint.engine.specialised; do not edit).',
        "",
        description,
        f"flexjoint sources: {stamp}",
        '"""',
        "import math",
        "",
        "from flexjoint.util.fma import llvm_fma as fma",
        "",
        "import numpy as np",
        "from numba import njit, prange",
        "",
        "from flexjoint.engine.fused import ACC_E2PREV, ACC_HEAD, ACC_T0, ACC_TPREV, ACC_TRAP, _keep_alive, _unmanaged",
        "from flexjoint.model.jets import rnea_jet_kernel",
        "from flexjoint.model.kernels import arm_views, mass_bias_flat",
        "",
        "POW2 = np.ldexp(1.0, np.arange(-1074, 1024))  # 2^k for the lanes' exp",
        f"N = {n}",
        f"NX = {st['nx']}",
        f"SIZE = {st['size']}",
        f"EXTENDED = {st['extended']}",
        f"WSIZE = {st['wsize']}",
        f"W_REF = {st['w_ref']}",
        f"W_CUR = {st['w_cur']}",
        f"W_SPRING = {st['w_spring']}",
        f"ELECTRIC = {st['electric']}",
        f"CODE = {'general' if general else 'specialised'!r}",
        "",
        "",
        '@njit(cache=True, error_model="numpy")',
        "def _coefficients(pf):",
        '    """The hoisted parameter-only values into pf[SIZE:EXTENDED]."""',
        *_indent(st["setup"]),
        "    return pf",
        "",
        "",
        '@njit(cache=True, error_model="numpy")',
        "def _rhs(t, s, u_given, use_given, noise, row, pf, w, u_out, ds):",
        *_indent(st["state"]),
        "    if use_given:",
        *_indent(st["given"], 2),
        "    else:",
        *_indent(st["ctrl"], 2),
        *_indent(st["out"]),
        *_indent(st["plant"]),
        "    return 0",
        "",
        "",
        '@njit(cache=True, error_model="numpy")',
        "def _ref_out(t, pf, w):",
        *_indent(st["ref_out"]),
        "    return 0",
        "",
        "",
        '@njit(cache=True, error_model="numpy")',
        "def _cur_out(s, u, pf, w):",
        *_indent([re.sub(r"\buu(\d+)\b", r"u[\1]", line) for line in st["cur_out"]]),
        *_indent([f"w[{st['w_cur'] + i}] = c0_{i}" for i in range(n)] if st["electric"] else []),
        "    return 0",
        "",
        "",
        '@njit(cache=True, error_model="numpy")',
        "def _spring_out(s, pf, w):",
        *_indent(st["spring_out"]),
        *_indent([f"w[{st['w_spring'] + i}] = k0_{i}" for i in range(n)]),
        "    return 0",
        "",
        "",
    ]
    body = head + _templates()
    if not general:
        lay = Layout(st["extended"], st["m"], n, st["nx"])
        body += function("_rhs_lanes", st["state"] + st["ctrl"] + st["out"] + st["plant"], lay)
        body += function("_rhs_lanes_given", st["state"] + st["given"] + st["out"] + st["plant"], lay)
        body += record(st["ref_lane"], lay, st["spring_out"], st["cur_out"] if st["electric"] else None)
        body += driver(lay)
    tail = ["", "", "def extend(pfs):",
            '    """Parameter sets (..., SIZE) with their hoisted values appended: (..., EXTENDED)."""',
            "    pfs = np.asarray(pfs, dtype=float)",
            "    out = np.zeros(pfs.shape[:-1] + (EXTENDED,))",
            "    out[..., :SIZE] = pfs",
            "    for row in out.reshape(-1, EXTENDED):",
            "        _coefficients(row)",
            "    return out", ""]
    return "\n".join(body + tail)
