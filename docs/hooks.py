"""MkDocs hooks of flexjoint's site: pages written at build time, so they cannot drift.

- ``reference/scenario-keys.md``: every scenario key, from the schema
  (:func:`flexjoint.scenario.keys.markdown`);
- ``api/**.md``: the API reference, one page per layer (a subpackage of flexjoint, its modules in
  turn) and one per subpackage inside a layer, written by mkdocstrings from the numpydoc
  docstrings. The modules are found by walking the package, so a new module has its page without
  an edit here.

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


def _package_page(folder: Path, name: str, level: int) -> tuple[list[str], list[Path]]:
    """A package's page (its docstring, then each of its modules), and its subpackages."""
    body = [f"# `{name}`", "", f"::: {name}", "    options:", "      heading_level: 2", ""]
    subpackages = []
    for entry in _public(folder):
        if entry.is_dir():
            subpackages.append(entry)
            link = "../" * (level - 1) + "/".join(_relative(entry).parts) + ".md"
            body += [f"## `{name}.{entry.name}`", "", f"{_summary(entry / '__init__.py')} [Its page]({link}).", ""]
        else:
            body += [f"::: {name}.{entry.stem}", "    options:", "      heading_level: 3", ""]
    return body, subpackages


def _relative(folder: Path) -> Path:
    return folder.relative_to(PACKAGE)


def api_pages() -> dict[str, str]:
    """The API reference pages: {path in docs/: markdown}. One page per layer (a subpackage of
    flexjoint: its modules in turn) and one per subpackage inside a layer; modules at the top, if
    any, get a page of their own."""
    pages, rows = {}, []
    todo = [entry for entry in _public(PACKAGE)]
    while todo:
        entry = todo.pop(0)
        parts = _relative(entry).with_suffix("").parts
        name = "flexjoint." + ".".join(parts)
        path = "api/" + "/".join(parts) + ".md"
        if entry.is_dir():
            body, subpackages = _package_page(entry, name, len(parts))
            todo += subpackages
            summary = _summary(entry / "__init__.py")
        else:
            body = [f"# `{name}`", "", f"::: {name}", "    options:", "      heading_level: 2", ""]
            summary = _summary(entry)
        pages[path] = "\n".join(body)
        rows.append(f"| [`{name}`]({path.removeprefix('api/')}) | {summary.replace('|', '/')} |")
    index = ["# API reference", "",
             "Written at build time from the numpydoc docstrings of every public module (mkdocstrings): "
             "one page per layer of the package and per subpackage inside a layer (the layers: docs/architecture.md). "
             "What most users import is at the top of the package: `flexjoint.load_scenario`, "
             "`simulate`, `load_urdf`, `linearize`, `tune`, `identify`, `export`, and the control "
             "classes of `flexjoint.control`.", "", "| module | what it holds |", "|---|---|", *rows, ""]
    pages["api/index.md"] = "\n".join(index)
    return pages


def on_files(files, config):
    from flexjoint.scenario.keys import markdown

    files.append(File.generated(config, "reference/scenario-keys.md", content=markdown()))
    for path, content in api_pages().items():
        files.append(File.generated(config, path, content=content))
    return files
