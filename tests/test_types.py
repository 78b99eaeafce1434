"""The package type-checks (issue 29): mypy, with the configuration of ``pyproject.toml``, on
every module of jaxgran, the public API's hints included."""

import pathlib
import re
import subprocess
import sys

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = pathlib.Path(__file__).resolve().parent.parent
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mypy"]


def test_mypy_passes_on_every_module(tmp_path):
    """``python -m mypy`` exits 0 from an empty cache (as on a fresh clone), having checked
    every module as a source of its own: none followed into, so none silenced (mypy hides the
    errors of a followed module that lies on sys.path, as an editable install's does), and no
    setting drops a module's errors (``follow_imports`` skip or silent, ``ignore_errors``)."""
    assert CONFIG["packages"] == ["jaxgran"] and "modules" not in CONFIG and "files" not in CONFIG
    for section in [CONFIG, *CONFIG["overrides"]]:
        assert "follow_imports" not in section and not section.get("ignore_errors"), section
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "mypy")],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    out = done.stdout + done.stderr
    assert done.returncode == 0, out
    checked = re.search(r"Success: no issues found in (\d+) source files", out)
    assert checked, out
    # every .py file, and its data folders (namespace packages to mypy)
    assert int(checked[1]) >= len(list((ROOT / "jaxgran").rglob("*.py"))), out
