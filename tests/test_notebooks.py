"""The notebooks run top to bottom (their grids are small), so they never rot."""

import json
import pathlib

import matplotlib
import pytest

NOTEBOOKS = sorted((pathlib.Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))
# the two longest (65 s and 33 s of the default suite's 13 min) run with -m slow; their library
# calls (jg.fit, jg.phase_diagram) are tested in test_inverse.py and test_phase.py
SLOW = {"02_phase_diagrams.ipynb", "03_inverse_problems.ipynb"}


@pytest.mark.parametrize(
    "path",
    [pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW else p for p in NOTEBOOKS],
    ids=lambda p: p.name,
)
def test_notebook_runs(path, monkeypatch, tmp_path):
    matplotlib.use("Agg")
    monkeypatch.chdir(tmp_path)
    cells = json.loads(path.read_text())["cells"]
    namespace = {"__name__": "__main__"}
    for k, cell in enumerate(cells):
        if cell["cell_type"] == "code":
            exec(compile("".join(cell["source"]), f"{path.name}[cell {k}]", "exec"), namespace)


def test_the_notebooks_are_there():
    assert [p.name for p in NOTEBOOKS] == [
        "01_theory_tour.ipynb",
        "02_phase_diagrams.ipynb",
        "03_inverse_problems.ipynb",
        "04_simulations.ipynb",
    ]


def test_readme_example_runs():
    readme = (pathlib.Path(__file__).parent.parent / "README.md").read_text()
    block = readme.split("```python\n", 1)[1].split("```", 1)[0]
    namespace = {}
    exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["diagram"].marginal.converged.any()
