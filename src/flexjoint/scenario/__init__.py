"""The scenario layer: a TOML file becomes objects, runs and run folders.

The schema and its overrides (:mod:`~flexjoint.scenario.schema`, the key reference
:mod:`~flexjoint.scenario.keys`), building the arm, controller, reference and conditions
(:mod:`~flexjoint.scenario.build`), ``simulate`` (:mod:`~flexjoint.scenario.api`), batches of
scenarios (:mod:`~flexjoint.scenario.batch`), the named controllers and conditions
(:mod:`~flexjoint.scenario.matrices`, ``matrix/*.toml``), and run folders, written
(:mod:`~flexjoint.scenario.io`) and read back (:mod:`~flexjoint.scenario.run_folder`).
"""
