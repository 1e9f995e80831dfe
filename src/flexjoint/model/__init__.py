"""The model layer: the arm, the plant and what acts on it; imports only :mod:`flexjoint.util`.

- the rigid arm, frozen (:mod:`~flexjoint.model.arm`), its presets with provenance
  (:mod:`~flexjoint.model.presets`), and its file formats: robot trees (:mod:`~flexjoint.model.chain`),
  URDF (:mod:`~flexjoint.model.urdf`) and MJCF (:mod:`~flexjoint.model.mjcf`);
- its algorithms: kinematics, NumPy dynamics (eq. (1)), Taylor-mode RNEA (:mod:`~flexjoint.model.jets`),
  the compiled Newton-Euler kernels (:mod:`~flexjoint.model.kernels`) and the closed form of D and h
  (:mod:`~flexjoint.model.closed_form`);
- the flexible-joint plant, eq. (4)-(5) (:mod:`~flexjoint.model.plant`) and its linearisation
  (:mod:`~flexjoint.model.linear`);
- what the loop is given: references such as trajectory (63) (:mod:`~flexjoint.model.reference`), and
  disturbances, noise and saturation (:mod:`~flexjoint.model.conditions`).
"""
