"""Inverse problems: recovery, calibrated error bars, flags and bad data (jaxgran.fit)."""

import json

import jax
import numpy as np
import pytest
from conftest import run_cli, run_cli_process, run_python

import jaxgran as jg

ALPHA = np.linspace(0.3, 0.95, 12)
TRUE = jg.Params(size_ratio=2.0, mass_ratio=3.0, phi=0.05, lam=0.7)


def on_rows(fn, p):
    """``fn`` on every row of a ``Params`` whose fields are scalars or (rows,) arrays."""
    leaves = np.broadcast_arrays(*(np.asarray(x, float) for x in jax.tree.leaves(p)))
    return np.asarray(jax.vmap(fn)(jax.tree.unflatten(jax.tree.structure(p), leaves)))


def synthetic(lam=0.7, rel_err=0.02):
    """Noiseless D0*(α) (α0 = α) at λ = ``lam`` and the rest of ``TRUE``."""
    y = on_rows(jg.D0, TRUE.replace(alpha=ALPHA, alpha0=ALPHA, lam=lam))
    return {"alpha": ALPHA, "alpha0": ALPHA, "D0": y, "D0_err": rel_err * y}


BASE = {"size_ratio": 2.0, "mass_ratio": 3.0, "phi": 0.05}


def test_noiseless_data_give_back_lambda():
    result = jg.fit("D0", synthetic(), free="lam", base=BASE, init={"lam": 2.0})
    assert abs(float(result.values["lam"]) - 0.7) < 1e-8
    assert bool(result.converged) and result.flags == []
    assert float(result.chi2) < 1e-12


def test_noiseless_pair_gives_back_alpha_and_alpha0():
    """One tracer's (γ0, D0*) pair determines (α, α0): two targets, two unknowns."""
    p = TRUE.replace(alpha=0.6, alpha0=0.85)
    row = {k: [float(f(p))] for k, f in (("gamma0", jg.gamma0), ("D0", jg.D0))}
    data = {**row, "gamma0_err": [0.01], "D0_err": [0.01]}
    base, init = {**BASE, "lam": 0.7}, {"alpha": 0.5, "alpha0": 0.5}
    result = jg.fit(["gamma0", "D0"], data, free=["alpha", "alpha0"], base=base, init=init)
    assert abs(float(result.values["alpha"]) - 0.6) < 1e-8
    assert abs(float(result.values["alpha0"]) - 0.85) < 1e-8
    assert result.dof == 0 and any("degrees of freedom" in f for f in result.flags)
    assert np.all(np.isfinite(np.asarray(result.covariance)))


@pytest.mark.slow  # 100 fits; .ci/run runs it
def test_error_bars_are_calibrated_and_vmap_equals_separate_fits():
    """400 noisy data sets fitted in one vmap: λ within 1σ in 60-76% of them, 2σ in ≥ 90%;
    the batched fits equal separate (jitted) ones."""
    clean = synthetic()
    noise = np.random.default_rng(0).standard_normal((400, ALPHA.size))
    Y = clean["D0"] + clean["D0_err"] * noise

    def one(y):
        return jg.fit("D0", {**clean, "D0": y}, free="lam", base=BASE)

    batch = jax.jit(jax.vmap(one))(Y)
    pull = np.abs(np.asarray(batch.values["lam"]) - 0.7) / np.asarray(batch.errors["lam"])
    assert np.all(np.asarray(batch.converged))
    assert 0.60 <= np.mean(pull < 1) <= 0.76
    assert np.mean(pull < 2) >= 0.90
    for i in (0, 7):
        single = one(Y[i])
        for a, b in zip(jax.tree.leaves(single), jax.tree.leaves(batch)):
            np.testing.assert_allclose(np.asarray(b)[i], np.asarray(a), rtol=1e-7, atol=1e-10)


@pytest.mark.slow  # a three-parameter fit's compile
def test_a_parameter_the_data_do_not_see_is_flagged():
    """p* depends on α and φ only: α0 free gets an infinite error bar and a flag."""
    y = on_rows(lambda p: jg.coefficients(p)["pstar"], jg.Params(alpha=ALPHA, phi=0.1))
    data = {"phi": np.full_like(ALPHA, 0.1), "alpha": ALPHA, "pstar": y, "pstar_err": 0.01 * y}
    result = jg.fit("pstar", data, free=["alpha0", "phi"], base={"alpha0": 0.5})
    assert np.isinf(float(result.errors["alpha0"]))
    assert (
        np.isfinite(float(result.errors["phi"])) and abs(float(result.values["phi"]) - 0.1) < 1e-8
    )
    assert any("alpha0 is not determined" in f for f in result.flags)


@pytest.mark.slow  # a second optimizer's compile
def test_adam_reaches_the_lbfgs_minimum():
    data = synthetic()
    data["D0"] = data["D0"] * (1 + 0.02 * np.sin(7 * ALPHA))  # a misfit: χ² > 0
    a, b = (jg.fit("D0", data, "lam", BASE, optimizer=o) for o in ("lbfgs", "adam"))
    assert bool(a.converged) and bool(b.converged)
    np.testing.assert_allclose(float(b.values["lam"]), float(a.values["lam"]), rtol=1e-6)


@pytest.mark.slow  # several starts' compiles
def test_multistart_finds_the_minimum_from_a_far_start():
    result = jg.fit("D0", synthetic(), free="lam", base=BASE, init={"lam": 50.0}, starts=8)
    assert abs(float(result.values["lam"]) - 0.7) < 1e-8


@pytest.mark.parametrize(
    "change, kwargs, message",
    [
        ({"D0": np.r_[np.nan, np.ones(ALPHA.size - 1)]}, {}, "target values must be finite"),
        ({"D0_err": np.zeros(ALPHA.size)}, {}, "errors must be finite and > 0"),
        ({}, {"target": "DT"}, "no column 'DT'"),
        ({}, {"free": "omega"}, "unknown free parameter 'omega'"),
        ({}, {"base": {**BASE, "phi": 0.95}}, "phi must be in"),
        ({"alpha": np.r_[1.5, ALPHA[1:]]}, {}, "alpha must be in (0, 1]"),
    ],
)
def test_bad_data_are_refused(change, kwargs, message):
    kw = dict(free="lam", base=BASE) | kwargs
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        jg.fit("D0", {**synthetic(), **change}, **kw)


def test_fewer_points_than_free_parameters_are_refused():
    one_row = {k: v[:1] for k, v in synthetic().items()}
    with pytest.raises(ValueError, match="cannot determine 2 free parameter"):
        jg.fit("D0", one_row, free=["lam", "phi"], base=BASE)


def test_cli_fit_reads_a_figure_csv(tmp_path):
    """``jaxgran fit`` on a CSV written like the simulation figures': JSON, flags, errors."""
    import pandas as pd

    path = tmp_path / "d.csv"
    pd.DataFrame({**synthetic(), "method": "MD", "lam": 0.7}).to_csv(path, index=False)
    common = [
        "fit", str(path), "--target", "D0", "--free", "lam", "--where", "method=MD",
        "--fixed", "size_ratio=2", "--fixed", "mass_ratio=3", "--fixed", "phi=0.05",
    ]  # fmt: skip
    done = run_cli_process(*common, "--json", "--starts", "1")
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert abs(out["values"]["lam"] - 0.7) < 1e-8 and out["converged"] and out["flags"] == []
    assert set(out) >= {"values", "errors", "covariance", "chi2_dof", "converged", "flags"}


@pytest.mark.slow  # 46 s: a fresh interpreter's float32 compiles; .ci/run runs it
def test_float32_fit_matches_float64():
    """With x64 off the same fit runs in float32, without NaN, and agrees with float64."""
    script = (
        "import numpy as np, jax, jaxgran as jg\n"
        "a = np.linspace(0.3, 0.95, 12)\n"
        "y = np.array([float(jg.D0(jg.Params(alpha=x, size_ratio=2.0, mass_ratio=3.0,"
        " phi=0.05, lam=0.7))) for x in a])\n"
        "r = jg.fit('D0', {'alpha': a, 'D0': y * (1 + 0.02 * np.sin(7 * a)), 'D0_err': 0.02 * y},"
        " 'lam', {'size_ratio': 2.0, 'mass_ratio': 3.0, 'phi': 0.05})\n"
        "assert r.values['lam'].dtype == np.float32\n"
        "print(float(r.values['lam']), float(r.errors['lam']))\n"
    )
    lam32, err32 = map(float, run_python(script).split())
    data = synthetic()
    data["D0"] = data["D0"] * (1 + 0.02 * np.sin(7 * ALPHA))
    ref = jg.fit("D0", data, "lam", BASE)
    # χ² is flat at its minimum: float32 places it to ~√eps32 of an error bar
    assert abs(lam32 - float(ref.values["lam"])) < 1e-2 * float(ref.errors["lam"])
    np.testing.assert_allclose(err32, float(ref.errors["lam"]), rtol=1e-3)


def test_a_sweep_dataset_is_valid_data():
    """An xarray Dataset (here a sweep, α0 following α in both) fits like a mapping."""
    ds = jg.sweep(jg.D0, jg.Params(**BASE, lam=0.7), alpha=ALPHA).rename(value="D0")
    ds["D0_err"] = 0.02 * ds.D0
    result = jg.fit("D0", ds, free="lam", base=BASE, init={"lam": 2.0})
    assert abs(float(result.values["lam"]) - 0.7) < 1e-8 and result.flags == []


def test_sonine_models_are_named_cached_and_refuse_what_they_do_not_offer():
    model = jg.sonine_model("b2", 2)
    assert model is jg.sonine_model("b2", 2) and model.__name__ == "b2"  # one per key: no recompile
    p = jg.Params(alpha=0.7, mass_ratio=2.0, lam=2.0)
    assert float(model(p)) == float(jg.sonine.solve(p, 2, transport=False).b[0])
    for key, order, text in (("DT", 4, "offers"), ("a2", 1, "order >= 2"), ("D0", 7, "1..6")):
        with pytest.raises(ValueError, match=text):
            jg.sonine_model(key, order)


@pytest.mark.slow  # an order-2 fit's compile; .ci/run runs it
def test_cli_sonine_fit_recovers_lambda_with_calibrated_errors(tmp_path):
    """Data made by the converged theory at order 2 (a light small tracer, ~10% above first
    Sonine): `fit --sonine 2` gives λ = 1 back, first Sonine does not (measured λ = 1.361);
    on 40 seeded noisy sets the converged fit's λ lies within 1σ in 60-85% of them (measured
    72.5%; a vmap of the 40 fits at order 4 did not compile in 15 min)."""
    alpha = np.linspace(0.3, 0.95, 8)
    truth = jg.Params(alpha=alpha, size_ratio=0.5, mass_ratio=0.25, phi=0.0785).broadcast()
    model = jg.sonine_model("D0", 2)
    y = np.asarray(jax.vmap(model)(truth))
    path = tmp_path / "data.csv"
    rows = ["alpha,size_ratio,mass_ratio,phi,D0,D0_err"]
    rows += [
        f"{float(a)!r},0.5,0.25,0.0785,{float(v)!r},{0.02 * float(v)!r}" for a, v in zip(alpha, y)
    ]
    path.write_text("\n".join(rows) + "\n")
    out = run_cli("fit", str(path), "--target", "D0", "--free", "lam", "--sonine", "2", "--json")
    assert out.returncode == 0, out.stderr
    assert abs(json.loads(out.stdout)["values"]["lam"] - 1.0) < 1e-6
    first = run_cli("fit", str(path), "--target", "D0", "--free", "lam", "--json")
    assert abs(json.loads(first.stdout)["values"]["lam"] - 1.0) > 0.2
    base = {"size_ratio": 0.5, "mass_ratio": 0.25, "phi": 0.0785}
    pulls, converged = [], []
    for noise in np.random.default_rng(0).standard_normal((40, alpha.size)):
        data = {"alpha": alpha, "D0": y * (1 + 0.02 * noise), "D0_err": 0.02 * y}
        r = jg.fit(model, data, free="lam", base=base, init={"lam": 1.5})  # compiled once
        pulls.append(abs(float(r.values["lam"]) - 1.0) / float(r.errors["lam"]))
        converged.append(bool(r.converged))
    assert all(converged) and 0.60 <= np.mean(np.array(pulls) < 1) <= 0.85
