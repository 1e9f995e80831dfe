"""The top layer: the ``flexjoint`` command (:mod:`~flexjoint.cli.main`; ``tune`` and
``tune-compare`` in :mod:`~flexjoint.cli.tune`)."""
