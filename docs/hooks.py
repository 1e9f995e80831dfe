"""MkDocs hooks of flexjoint's site: pages written at build time, so they cannot drift.

- ``reference/scenario-keys.md``: every scenario key, from the schema
  (:func:`flexjoint.scenario_keys.markdown`).

The notebooks (``notebooks/*.ipynb``, links to those of ``examples/``) are rendered, and executed
unless ``FLEXJOINT_DOCS_EXECUTE=false``, by mkdocs-jupyter.
"""

from __future__ import annotations

from mkdocs.structure.files import File


def on_files(files, config):
    from flexjoint.scenario_keys import markdown

    files.append(File.generated(config, "reference/scenario-keys.md", content=markdown()))
    return files
