"""The engine layer: scenarios' pieces traced once and run as compiled loops.

:mod:`~flexjoint.engine.specialised` traces every law into straight-line statements and compiles
them (C or numba); :mod:`~flexjoint.engine.fused` holds the numba loop templates (RK4, the metrics
recorder, batches), :mod:`~flexjoint.engine.run` runs single runs, batches and playback, and
:mod:`~flexjoint.engine.simulate` is the closed loop: compiled, the Python reference loop, or
SciPy's adaptive solvers. Imports the layers below it (results, control, model, util).
"""
