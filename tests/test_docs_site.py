"""The documentation site builds with ``mkdocs build --strict``: a broken link, a page missing
from the navigation's files or an API reference to a name that does not exist fails here. The
notebooks are rendered without running them (nbmake runs them in the suite already)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocs", reason="the docs extra: pip install -e '.[docs]'")
    env = {**os.environ, "FLEXJOINT_DOCS_EXECUTE": "false", "NO_MKDOCS_2_WARNING": "1"}
    res = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    site = tmp_path / "site"
    for page in ("index.html", "getting-started/index.html", "reference/scenario-keys/index.html",
                 "notebooks/04_tuning/index.html", "api/index.html", "guide/command-line/index.html"):
        assert (site / page).is_file(), page
    keys = (site / "reference" / "scenario-keys" / "index.html").read_text()
    assert "drive.K" in keys and "controller.gamma" in keys
    api = (site / "api" / "index.html").read_text()
    modules = [p.stem for p in (ROOT / "src" / "flexjoint").iterdir()
               if not p.name.startswith("_") and (p.suffix == ".py" or (p / "__init__.py").is_file())]
    for module in modules:  # every public module and subpackage has its page, written from its docstrings
        assert f"flexjoint.{module}</code>" in api and (site / "api" / module / "index.html").is_file(), module
    control = (site / "api" / "control" / "index.html").read_text()
    assert "FeedbackLinearization" in control and "eq. (17)" in control
