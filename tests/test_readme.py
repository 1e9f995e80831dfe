"""The README's two set-up commands, and CI running the test command verbatim."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _setup_commands():
    text = (ROOT / "README.md").read_text()
    setup = text.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```sh\n(.+?)\n```", setup)


def test_readme_opens_with_two_setup_commands():
    commands = _setup_commands()
    assert len(commands) == 2
    assert commands[0].endswith("flexjoint reproduce") and "pip install" in commands[0]
    assert "pytest" in commands[1] and "[test]" in commands[1]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert _setup_commands()[1] in ci


def _run_python_blocks(path: Path) -> int:
    """Run every Python block of ``path`` alone, as written, with its own imports (horizons
    shortened to keep it quick); the number of blocks."""
    text = path.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    for i, block in enumerate(blocks):
        short = block.replace("t_final=2.0", "t_final=0.05").replace('"simulation.t_final": 5.0', '"simulation.t_final": 0.05')
        namespace: dict = {}  # a block of its own: nothing from the blocks before it
        exec(compile(short, f"{path.name} block {i + 1}", "exec"), namespace)
        if "result" in namespace and hasattr(namespace["result"], "meta"):
            assert namespace["result"].status == "ok"
            assert namespace["result"].meta["loop"] == "compiled"  # the object API takes the compiled loop
    return len(blocks)


def test_readme_python_examples_run():
    assert _run_python_blocks(ROOT / "README.md") >= 2


GUIDE = [ROOT / "docs" / "getting-started.md", *sorted((ROOT / "docs" / "guide").glob("*.md"))]


@pytest.mark.parametrize("page", GUIDE, ids=lambda p: p.stem)
def test_the_user_guide_python_examples_run(page, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)  # what a block writes lands here
    _run_python_blocks(page)


def test_readme_is_a_front_page():
    text = (ROOT / "README.md").read_text()
    assert len(text.encode()) <= 10_000
    assert "docs/view/panda.png" in text and "## How to cite" in text and "mkdocs serve" in text
