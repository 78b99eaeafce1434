"""Docs that cannot go stale: the generated validation tables, links and images, lint, the
public API (issue 17)."""

import doctest
import importlib
import pathlib
import re
import subprocess
import sys

import jax
import numpy as np
import pytest
from conftest import run_python

import jaxgran as jg
from jaxgran.report import validation_markdown
from jaxgran.results import results_markdown

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), ROOT / "benchmarks/README.md"]


def test_validation_tables_are_generated_from_the_figure_csvs(tmp_path):
    """docs/validation.md is exactly what ``jaxgran report`` makes of figures/*.csv (the
    command's one real process: the installed console script where there is one)."""
    script = pathlib.Path(sys.executable).with_name("jaxgran")
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "jaxgran"]
    out, results = tmp_path / "validation.md", tmp_path / "results.md"
    done = subprocess.run([*command, "report", "--figures", str(ROOT / "figures"), "--out",
                           str(out), "--results", str(results)], capture_output=True,
                          text=True)  # fmt: skip
    assert done.returncode == 0 and done.stdout.split() == [str(out), str(results)], done.stderr
    committed = (ROOT / "docs" / "validation.md").read_text()
    assert committed == out.read_text() == validation_markdown(ROOT / "figures"), (
        "docs/validation.md is stale: run `jaxgran report`"
    )


def test_results_are_generated_from_the_figure_csvs():
    """docs/results.md is exactly what ``jaxgran report`` makes of figures/*.csv."""
    committed = (ROOT / "docs" / "results.md").read_text()
    assert committed == results_markdown(ROOT / "figures"), (
        "docs/results.md is stale: run `jaxgran report`"
    )


def test_report_writes_both_generated_pages(tmp_path, monkeypatch):
    """``jaxgran report`` writes validation.md and results.md, each as committed; XLA_FLAGS is
    restored after the in-process CLI sets it."""
    from jaxgran import cli

    monkeypatch.setenv("XLA_FLAGS", "")
    out, results = tmp_path / "validation.md", tmp_path / "results.md"
    argv = ["report", "--figures", str(ROOT / "figures"), "--out", str(out)]
    assert cli.main([*argv, "--results", str(results)]) == 0
    assert out.read_text() == (ROOT / "docs" / "validation.md").read_text()
    assert results.read_text() == (ROOT / "docs" / "results.md").read_text()


@pytest.mark.parametrize("page", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_and_image_resolves(page):
    text = page.read_text()
    targets = re.findall(r"!?\[[^\]]*\]\(([^)\s]+)\)", text)
    assert targets or page != ROOT / "README.md"
    for target in targets:
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue  # an external address or an anchor on the same page
        path = (page.parent / target.split("#")[0]).resolve()
        assert path.exists(), f"{page.name}: broken link {target}"


def test_readme_is_short_and_starts_with_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.encode()) <= 6000
    block = readme.split("```bash\n", 1)[1].split("```", 1)[0]
    assert ".venv/bin/jaxgran figures" in block and ".venv/bin/python -m pytest" in block
    assert "2410.18874" in readme and "LICENSE" in readme and "CITATION.cff" in readme


EXAMPLES = sorted(
    ".".join(path.relative_to(ROOT).with_suffix("").parts)
    for path in (ROOT / "jaxgran").rglob("*.py")
    if ">>>" in path.read_text()
)


def test_docstring_examples_run():
    """Every ``>>>`` example in the package runs and prints what its docstring says."""
    results = {m: doctest.testmod(importlib.import_module(m)) for m in EXAMPLES}
    assert not [m for m, r in results.items() if r.failed], results
    assert sum(r.attempted for r in results.values()) >= 4, results


def test_ruff_is_clean():
    for args in (["check", "."], ["format", "--check", "."]):
        done = subprocess.run(
            [sys.executable, "-m", "ruff", *args], cwd=ROOT, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stdout + done.stderr


def test_import_is_light():
    """``import jaxgran`` loads neither matplotlib, pandas, xarray nor numba."""
    script = (
        "import sys, jaxgran\n"
        "print(' '.join(m for m in ('matplotlib', 'pandas', 'xarray', 'numba', 'optax')"
        " if m in sys.modules))\n"
    )
    assert run_python(script).strip() == ""


def test_alpha0_default_follows_alpha_and_works_as_a_vmap_spec():
    """alpha0 = None is kept: a Params spec maps alpha only, and α0 follows α."""
    alphas = np.array([0.5, 0.7, 0.9])
    batched = jax.vmap(jg.D0, in_axes=(jg.Params(alpha=0, size_ratio=None, mass_ratio=None,
                                                  phi=None, lam=None, gstar=None),))  # fmt: skip
    out = batched(jg.Params(alpha=alphas, mass_ratio=2.0))
    ref = [float(jg.D0(jg.Params(alpha=a, alpha0=a, mass_ratio=2.0))) for a in alphas]
    np.testing.assert_allclose(out, ref, rtol=1e-13)
    # with alpha0 given, the same spec leaves alpha0 unmapped
    fixed = jax.vmap(jg.D0, in_axes=(jg.Params(alpha=0, alpha0=None, size_ratio=None,
                                                mass_ratio=None, phi=None, lam=None,
                                                gstar=None),))(
        jg.Params(alpha=alphas, alpha0=0.8, mass_ratio=2.0)
    )  # fmt: skip
    ref = [float(jg.D0(jg.Params(alpha=a, alpha0=0.8, mass_ratio=2.0))) for a in alphas]
    np.testing.assert_allclose(fixed, ref, rtol=1e-13)
    # the gradient with α0 tied to α is the total derivative
    g = jax.grad(jg.D0)(jg.Params(alpha=0.7, mass_ratio=2.0))
    assert g.alpha0 is None
    split = jax.grad(jg.D0)(jg.Params(alpha=0.7, alpha0=0.7, mass_ratio=2.0))
    np.testing.assert_allclose(g.alpha, split.alpha + split.alpha0, rtol=1e-12)


def test_coefficients_is_a_pytree_with_dict_access():
    c = jg.coefficients(jg.Params(alpha=0.8, mass_ratio=2.0))
    assert isinstance(c, jg.Coefficients) and tuple(c) == jg.KEYS == tuple(c.keys())
    assert c["D0"] is c.D0 and dict(c)["Lambda"] is c.Lambda
    assert set(jg.DESCRIPTIONS) == set(jg.KEYS)
    assert len(jax.tree.leaves(c)) == len(jg.KEYS)
    with pytest.raises(KeyError):
        c["nope"]


def test_the_docs_list_the_coefficient_keys_in_order():
    text = " ".join((ROOT / "docs" / "theory.md").read_text().split())
    assert f"`coefficients(p)` keys: `{', '.join(jg.KEYS)}`" in text
