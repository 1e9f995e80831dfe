"""MkDocs hooks of flexjoint's site: pages written at build time, so they cannot drift.

- ``reference/scenario-keys.md``: every scenario key, from the schema
  (:func:`flexjoint.scenario_keys.markdown`);
- ``notebooks/*.ipynb``: the notebooks of ``examples/``, rendered (and executed, unless
  ``FLEXJOINT_DOCS_EXECUTE=false``) by mkdocs-jupyter.
"""

from __future__ import annotations

from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]


def on_files(files, config):
    from flexjoint.scenario_keys import markdown

    files.append(File.generated(config, "reference/scenario-keys.md", content=markdown()))
    for book in sorted((ROOT / "examples").glob("*.ipynb")):
        files.append(File.generated(config, f"notebooks/{book.name}", abs_src_path=str(book)))
    return files
