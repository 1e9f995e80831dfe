"""The bottom layer: what every other layer may use and which knows nothing of robots.

Errors and exit codes (:mod:`~flexjoint.util.errors`), atomic file writes
(:mod:`~flexjoint.util.atomic`), one process per output folder and Ctrl-C as a stop request
(:mod:`~flexjoint.util.guard`), the system C compiler (:mod:`~flexjoint.util.compiler`) and numba's
cache, guarded across processes and keyed by flexjoint's sources (:mod:`~flexjoint.util.numba_cache`),
and the fused multiply-add of the compiled code (:mod:`~flexjoint.util.fma`).
"""
