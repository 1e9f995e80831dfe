"""MkDocs hooks of flexjoint's site: pages written at build time, so they cannot drift.

- ``reference/scenario-keys.md``: every scenario key, from the schema
  (:func:`flexjoint.scenario_keys.markdown`);
- ``api/*.md``: the API reference, one page per public module of the package and one per
  subpackage (its modules in turn), written by mkdocstrings from the numpydoc docstrings. The
  modules are found by walking the package, so a new module has its page without an edit here.

The notebooks (``notebooks/*.ipynb``, links to those of ``examples/``) are rendered, and executed
unless ``FLEXJOINT_DOCS_EXECUTE=false``, by mkdocs-jupyter.
"""

from __future__ import annotations

import ast
from pathlib import Path

from mkdocs.structure.files import File

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "flexjoint"


def _summary(path: Path) -> str:
    """The first line of a module's docstring (read without importing it)."""
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def _public(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if not p.name.startswith("_") and
                  (p.suffix == ".py" or (p / "__init__.py").is_file()))


def api_pages() -> dict[str, str]:
    """The API reference pages: {path in docs/: markdown}."""
    pages, rows = {}, []
    for entry in _public(PACKAGE):
        name = "flexjoint." + entry.stem
        if entry.is_dir():
            members = [name] + ["flexjoint." + entry.name + "." + p.stem for p in _public(entry) if p.suffix == ".py"]
            summary = _summary(entry / "__init__.py")
        else:
            members, summary = [name], _summary(entry)
        body = [f"# `{name}`", ""]
        for member in members:
            body += [f"::: {member}", "    options:", f"      heading_level: {2 if member == name else 3}", ""]
        pages[f"api/{entry.stem}.md"] = "\n".join(body)
        rows.append(f"| [`{name}`]({entry.stem}.md) | {summary.replace('|', '/')} |")
    index = ["# API reference", "",
             "Written at build time from the numpydoc docstrings of every public module (mkdocstrings). "
             "What most users import is at the top of the package: `flexjoint.load_scenario`, "
             "`simulate`, `load_urdf`, `linearize`, `tune`, `identify`, `export`, and the control "
             "classes of `flexjoint.control`.", "", "| module | what it holds |", "|---|---|", *rows, ""]
    pages["api/index.md"] = "\n".join(index)
    return pages


def on_files(files, config):
    from flexjoint.scenario_keys import markdown

    files.append(File.generated(config, "reference/scenario-keys.md", content=markdown()))
    for path, content in api_pages().items():
        files.append(File.generated(config, path, content=content))
    return files
