"""The studies layer: many runs that answer one question, each with its report.

Controllers x conditions (:mod:`~flexjoint.studies.compare`), the step-size study
(:mod:`~flexjoint.studies.convergence`), sweeps with resume and Dask (:mod:`~flexjoint.studies.sweep`),
tuning (:mod:`~flexjoint.studies.tune`) and the fair comparison (:mod:`~flexjoint.studies.fair`),
identification from a robot's log (:mod:`~flexjoint.studies.identification`) and the paper's
reproduction (:mod:`~flexjoint.studies.reproduce`). Beside it, at the same rank and independent
of it, stands :mod:`flexjoint.export`.
"""
