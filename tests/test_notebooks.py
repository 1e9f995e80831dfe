"""The example notebooks are committed without outputs (CI executes them with nbmake: they are
collected from examples/ by pytest's --nbmake, see pyproject.toml)."""

from pathlib import Path

import nbformat
import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.ipynb"))


def test_there_are_the_four_notebooks():
    names = [p.name for p in EXAMPLES]
    assert names == ["01_reproduce_simulation_1.ipynb", "02_custom_controller.ipynb", "03_monte_carlo.ipynb",
                     "04_tuning.ipynb"]


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_outputs_are_stripped(path):
    book = nbformat.read(path, as_version=4)
    for cell in book.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, f"{path.name}: strip the outputs"
