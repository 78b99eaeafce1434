"""The dilute gas's heat flux beyond first Sonine (jaxgran.gas_transport): the two-particle
quadrature against Eq. (1.16) and sonine's cooling rate, the inelastic hard-disk collision
frequency ν_κ of the Maxwellian first Sonine, the elastic hard-disk Sonine series of κ, the
sources with a non-Maxwellian f^(0), μ* = 0 when α = 1, batching and float32; at finite φ
the Enskog hard-disk conductivity, the collisional-transfer moments against Garzó–Dufty and
momentum conservation, the unchanged dilute limit."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import eval_genlaguerre

import jaxgran as jg
from jaxgran import collision_moments, sonine
from jaxgran import gas_transport as gt


def test_quadrature_normalization_is_the_cooling_rate():
    """−½√(2π) E[Δ(c1²) + Δ(c2²)] is ζ*: Eq. (1.16) for Maxwellians, and sonine's weak-form
    cooling rate with Sonine coefficients a (a different quadrature), to 1e-12."""
    a = (0.05, -0.02)
    gas = jg.Params(alpha=0.6)
    for alpha, ds in ((1.0, 0.0), (0.8, 0.3), (0.5, 0.1), (0.3, 0.7)):
        assert abs(gt.cooling_rate(alpha, ds) - jg.zeta_star(alpha, ds, 0.0)) < 1e-12
        ref = sonine.cooling_rate(gas.replace(alpha=alpha), 1.0, a, a, delta0_star=ds)
        assert abs(gt.cooling_rate(alpha, ds, a) - ref) < 1e-12


@pytest.mark.parametrize("alpha", [1.0, 0.9, 0.6, 0.3])
def test_first_sonine_collision_frequency_of_inelastic_hard_disks(alpha):
    """Δ* = 0 (inelastic hard disks), Maxwellian: Λ_11 = √(π/2) ν_κ*/ν_κ*(α = 1), with
    ν_κ* = (1+α)/d [(d−1)/2 + 3(d+8)(1−α)/16] of Garzó and Dufty (d = 2), to 1e-12; so
    κ*[1] = 1 at α = 1 (κ0 = (2/σ)√(T/πm), the elastic first-Sonine conductivity)."""
    m = gt.heat_matrix(alpha, 0.0, (), 1)
    nu_kappa = (1 + alpha) * (0.5 + 3 * 10 * (1 - alpha) / 16)
    assert float(m[0, 0]) == pytest.approx(math.sqrt(math.pi / 2) * nu_kappa, rel=1e-12)


def test_elastic_hard_disk_conductivity_series():
    """α = 1: symmetric positive definite matrix, κ[2]/κ[1] = 39/38, and a monotone,
    converging series (K = 1..6: 1, 1.02632, 1.02910, 1.02957, 1.02968, 1.02971); μ* = 0.
    The source is δ_j1 here, so order K is the leading K×K block."""
    m = np.asarray(gt.heat_matrix(1.0, 0.0, (), 6))
    assert np.allclose(m, m.T, atol=1e-13, rtol=0) and np.all(np.linalg.eigvalsh(m) > 0)
    kappa = np.array([np.linalg.solve(m[:k, :k], np.eye(k)[0])[0] for k in range(1, 7)])
    ratio = kappa / kappa[0]
    assert ratio[1] == pytest.approx(39 / 38, abs=1e-12)
    steps = np.diff(ratio)
    assert np.all(steps > 0) and np.all(np.diff(steps) < 0) and steps[-1] < 3e-5
    assert ratio[-1] == pytest.approx(1.029711, abs=1e-6)
    h = gt.heat_flux(1.0, K=2, P=2)
    assert float(h.kappa) == pytest.approx(math.sqrt(math.pi / 2) * kappa[1], rel=1e-12)
    assert float(h.kappa_1) == pytest.approx(1.0, rel=1e-12) and abs(float(h.mu)) < 1e-14


def _reference_matrix(d, K, alpha, delta_star):
    """A small independent implementation of the Maxwellian Λ_jk in d dimensions (NumPy,
    SciPy's Laguerre polynomials L^{(d/2)}, all 2d coordinates on tensor rules); normalized
    as the module's in d = 2."""
    x, wx = collision_moments._half_line_rule(4 * K + 2)
    y, wy = np.polynomial.hermite.hermgauss(2 * K + 2)
    axes, weights = [x] + [y] * (2 * d - 1), [wx] + [wy / np.sqrt(np.pi)] * (2 * d - 1)
    grid = np.meshgrid(*axes, indexing="ij")
    w = np.prod(np.meshgrid(*weights, indexing="ij"), axis=0)
    c1 = [(a + b) / np.sqrt(2) for a, b in zip(grid[:d], grid[d:])]
    c2 = [(b - a) / np.sqrt(2) for a, b in zip(grid[:d], grid[d:])]
    q = (1 + alpha) * grid[0] / np.sqrt(2) + delta_star
    c1p, c2p = [c1[0] - q, *c1[1:]], [c2[0] + q, *c2[1:]]

    def vector(c, k):
        return [eval_genlaguerre(k, d / 2, sum(v**2 for v in c)) * v for v in c]

    m = np.zeros((K, K))
    for j, k in np.ndindex(K, K):
        test = [sum(t) for t in zip(vector(c1p, j + 1), vector(c2p, j + 1))]
        test = [t - u - v for t, u, v in zip(test, vector(c1, j + 1), vector(c2, j + 1))]
        m[j, k] = -np.sum(w * sum(t * s for t, s in zip(test, vector(c1, k + 1)))) / d
    return math.sqrt(2 * math.pi) * m


def test_matrix_against_an_independent_implementation():
    """The reference implementation gives Chapman and Cowling's hard-sphere factor
    κ[2]/κ[1] = 1 + 1/44 in d = 3 (the method), and in d = 2 the module's matrix, Δ* > 0
    and α < 1 included, to 1e-12."""
    m3 = _reference_matrix(3, 2, 1.0, 0.0)
    assert np.linalg.solve(m3, [1, 0])[0] * m3[0, 0] == pytest.approx(1 + 1 / 44, abs=1e-12)
    for alpha, ds in ((1.0, 0.0), (0.7, 0.23), (0.3, 0.6)):
        ours = np.asarray(gt.heat_matrix(alpha, ds, (), 2))
        np.testing.assert_allclose(ours, _reference_matrix(2, 2, alpha, ds), rtol=1e-12, atol=1e-13)


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_sources_with_a_non_maxwellian_hss():
    """K = 1, P = 2: the ∇ln T source is 1 + 2a2 + T∂_T a2 (by hand: ½∫u e^{−u} L_1^{(1)}
    [(2 − u)F + (u − 1)F′ − (T∂_T a2) S_2] du, the IHS's 1 + 2a2 plus the manifold slope) and
    the ∇ln n source is a2; momentum: the k = 0 source vanishes for any a, da."""
    m = sonine.manifold(jg.Params(alpha=0.7), 2, 1)
    src_T, src_n = gt._sources(m.a, m.da, 1, jnp.float64)
    assert float(src_T[0]) == pytest.approx(float(1 + 2 * m.a[0] - 0.5 * m.da[0]), rel=1e-13)
    assert float(src_n[0]) == pytest.approx(float(m.a[0]), rel=1e-13)
    a, da = jnp.array([-0.08, 0.03, -0.01]), jnp.array([-0.03, 0.02, 0.01])
    u, w = collision_moments._laguerre_rule(6, 1.0)  # ∫ u e^{−u} s(u) du of the ∇ln T source
    F = 1 + sum(c * np.polynomial.laguerre.lagval(u, np.eye(5)[k]) for k, c in zip((2, 3, 4), a))
    dF = sum(c * np.polynomial.laguerre.lagval(u, np.polynomial.laguerre.lagder(np.eye(5)[k]))
             for k, c in zip((2, 3, 4), a))  # fmt: skip
    t = sum(
        -0.5 * c * np.polynomial.laguerre.lagval(u, np.eye(5)[k]) for k, c in zip((2, 3, 4), da)
    )
    assert abs(np.sum(w * ((2 - u) * F + (u - 1) * dF - t))) < 1e-13


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_inelastic_values_batching_and_float32():
    """α < 1 with the order-P HSS: κ* and μ* finite, μ* ≠ 0 (from the a_p), κ* settled in K to
    1% at α = 0.9; vmap over α equals the loop; float32 stays within 1e-3."""
    alphas = jnp.array([0.9, 0.7])
    out = jax.vmap(lambda a: gt.heat_flux(a, K=3, P=2))(alphas)
    for k, alpha in enumerate(alphas):
        one = gt.heat_flux(float(alpha), K=3, P=2)
        np.testing.assert_allclose(out.kappa[k], one.kappa, rtol=1e-12)
        np.testing.assert_allclose(out.mu[k], one.mu, rtol=1e-12)
    assert np.all(out.mu < 0) and np.all(out.kappa > 0.9)
    lo = gt.heat_flux(np.float32(0.9), K=3, P=2)
    assert lo.kappa.dtype == jnp.float32 and np.isfinite(lo.kappa) and np.isfinite(lo.mu)
    assert float(lo.kappa) == pytest.approx(float(out.kappa[0]), rel=1e-3)


# ---------------------------------------------------------------- finite φ (Enskog)


def _enskog_hard_disks(phi):
    """The Enskog first-Sonine conductivity of elastic hard disks, in units of the dilute
    κ0 = (2/σ)√(T/πm): κ*/κ0 = (1/χ)(1 + 3φχ/2)² + (4/π)φ²χ, of which κ_k* = (1 + 3φχ/2)/χ.
    D. M. Gass, J. Chem. Phys. 54, 1898 (1971) (Enskog theory for a rigid-disk fluid); the
    d = 2, α = 1 case of Garzó and Dufty, Phys. Rev. E 59, 5895 (1999),
    κ* = κ_k*[1 + 3·2^{d−2}/(d+2) φχ(1+α)] + 2^{2d+1}(d−1)/((d+2)²π) φ²χ(1+α), which at d = 3
    is Chapman and Cowling's λ/λ0 = (1/χ)(1 + 12φχ/5)² + (512/25π)φ²χ (their
    1/Y + 6/5 + 0.7575Y, Y = 4φχ, at first Sonine). The last term is the bulk-like one."""
    chi = float(jg.chi(phi))
    kinetic = (1 + 1.5 * phi * chi) / chi
    bulk = 4 / math.pi * phi**2 * chi
    return kinetic * (1 + 1.5 * phi * chi) + bulk, kinetic, bulk


def test_elastic_enskog_conductivity_of_hard_disks():
    """α = 1, K = P = 1 at φ = 0.05, 0.15, 0.3 (one vmap over φ): κ*, κ_k* and κ_c* are
    the Enskog hard-disk values (_enskog_hard_disks) to 1e-12; μ* = 0; the loop equals the
    vmap (so jit and vmap over φ work)."""
    phis = jnp.array([0.05, 0.15, 0.3])
    out = jax.vmap(lambda x: gt.heat_flux(1.0, K=1, P=1, phi=x))(phis)
    for k, phi in enumerate(phis.tolist()):
        total, kinetic, bulk = _enskog_hard_disks(phi)
        assert float(out.kappa[k]) == pytest.approx(total, rel=1e-12)
        assert float(out.kappa_k[k]) == pytest.approx(kinetic, rel=1e-12)
        assert float(out.kappa_c[k]) == pytest.approx(total - kinetic, rel=1e-12)
        assert float(out.kappa_1[k]) == pytest.approx(total, rel=1e-12)
        assert abs(float(out.mu[k])) < 1e-14 and abs(float(out.mu_c[k])) < 1e-14
        one = gt.heat_flux(1.0, K=1, P=1, phi=phi)
        assert float(one.kappa) == pytest.approx(float(out.kappa[k]), rel=1e-13)
    assert bulk > 0


def test_transfer_moments_of_inelastic_hard_disks():
    """Δ* = 0, Maxwellian (inelastic hard disks): the collisional-transfer moments are Garzó
    and Dufty's (1999) first-Sonine Enskog terms at d = 2, to 1e-12. The 𝓚 source of 𝓐
    adds (3/8)(1+α)²(2α − 1)φχ to the kinetic source 1; the 𝓐 part of q_c is κ_k*·(3/4)(1+α)φχ;
    the bulk part is (2/π)(1+α)φ²χ."""
    for alpha in (0.95, 0.7, 0.4):
        src_T, _, flux, bulk = gt.transfer_moments(alpha, 0.0, (), (), 1)
        expected = 3 / 8 * (1 + alpha) ** 2 * (2 * alpha - 1)
        assert 2 / math.pi * float(src_T[1]) == pytest.approx(expected, rel=1e-12, abs=1e-14)
        q = float(flux[0]) / math.sqrt(math.pi / 2)
        assert q == pytest.approx(0.75 * (1 + alpha), rel=1e-12)
        assert float(bulk) == pytest.approx(1 + alpha, rel=1e-12)


@pytest.mark.parametrize("alpha", [1.0, 0.8, 0.4])
def test_momentum_solvability_is_the_collisional_pressure(alpha):
    """The k = 0 (momentum) test equations: ⟨V, 𝐀⟩ = ⟨V, 𝐂⟩ = 0 with a Maxwellian f^(0), at the
    Δ-model's Δ*(α): the 𝓚 moments cancel the pressure terms ½(p_T − 1) and ½(ξ − 1) of
    Eq. (1.13.1b) (jaxgran.gas, by autodiff) to 1e-13 at φ = 0.1, 0.25. This ties 𝓚's
    normalization, its Δ term and the ½φ∂_φ ln χ factor to the paper's p*."""
    ds = float(jg.delta_star(alpha))
    src_T, src_n, _, _ = gt.transfer_moments(alpha, ds, (), (), 1)
    for phi in (0.1, 0.25):
        chi = jg.chi(phi)
        y = phi * float(chi)
        grad = 1 + 0.5 * float(jax.jvp(jg.chi, (phi,), (phi,))[1] / chi)
        p_T, xi = float(jg.gas.dp_dT(alpha, phi)), float(jg.gas.dp_dn(alpha, phi))
        assert abs(0.5 * (p_T - 1) + 2 / math.pi * y * float(src_T[0])) < 1e-13
        assert abs(0.5 * (xi - 1) + 2 / math.pi * y * grad * float(src_n[0])) < 1e-13


def test_dilute_limit_is_unchanged():
    """φ = 0 (the default and explicit) gives the dilute module's values before finite φ
    was added (pinned from that code) to 1e-12, with no collisional parts."""
    h = gt.heat_flux(0.7, K=2, P=2)
    z = gt.heat_flux(0.7, K=2, P=2, phi=0.0)
    for out in (h, z):
        assert float(out.kappa) == pytest.approx(0.9400395639504949, rel=1e-12)
        assert float(out.mu) == pytest.approx(-0.061285598592677626, rel=1e-12)
        assert float(out.kappa_1) == pytest.approx(0.7937600623745135, rel=1e-12)
        assert float(out.kappa_c) == 0.0 and float(out.mu_c) == 0.0


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_mu_vanishes_when_elastic_at_every_order_and_density():
    """α = 1: μ* = μ_k* + μ_c* = 0 at K = 1..3 and φ = 0, 0.1, 0.3 (P = 2: a_p = 0 there)."""
    phis = jnp.array([0.0, 0.1, 0.3])
    for K in (1, 2, 3):
        out = jax.vmap(lambda x, K=K: gt.heat_flux(1.0, K=K, P=2, phi=x))(phis)
        assert np.all(np.abs(np.asarray(out.mu)) < 1e-13)
        assert np.all(np.abs(np.asarray(out.mu_k)) < 1e-13)


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_dense_inelastic_values_and_float32():
    """α = 0.7, φ = 0.2, K = 3, P = 2: finite, κ_c* > 0, μ* < 0 (as dilute), and the
    collisional parts grow with φ; float32 gives no NaN and agrees to 1e-3; jax.grad in φ
    equals a central difference."""
    phis = jnp.array([0.1, 0.2])
    out = jax.vmap(lambda x: gt.heat_flux(0.7, K=3, P=2, phi=x))(phis)
    assert np.all(np.isfinite(np.asarray(out.kappa))) and np.all(np.asarray(out.kappa_c) > 0)
    assert out.kappa_c[1] > out.kappa_c[0] and np.all(np.asarray(out.mu) < 0)
    lo = gt.heat_flux(np.float32(0.7), K=3, P=2, phi=np.float32(0.2))
    assert lo.kappa.dtype == jnp.float32
    assert np.isfinite(lo.kappa) and np.isfinite(lo.mu) and np.isfinite(lo.mu_c)
    assert float(lo.kappa) == pytest.approx(float(out.kappa[1]), rel=1e-3)
    assert float(lo.mu) == pytest.approx(float(out.mu[1]), rel=1e-3)
    kappa = lambda x: gt.heat_flux(0.7, K=3, P=2, phi=x).kappa  # noqa: E731
    slope, h = float(jax.grad(kappa)(0.2)), 1e-5
    assert slope == pytest.approx(float(kappa(0.2 + h) - kappa(0.2 - h)) / (2 * h), rel=1e-7)


def test_momentum_residual_with_a_non_maxwellian_hss():
    """P = 2, α = 0.5, φ = 0.2: with the order-P f^(0) the momentum test equation is no longer
    exact, as p* (Eq. 1.13.1b) is the Maxwellian one; its residual stays below 1% of the
    collisional pressure term ½(p_T − 1) (measured: 0.04% for 𝐀, 0.2% for 𝐂 at P = 4)."""
    alpha, phi = 0.5, 0.2
    m = sonine.manifold(jg.Params(alpha=alpha, phi=phi), 2, 1)
    chi = float(jg.chi(phi))
    y, grad = phi * chi, 1 + 0.5 * float(jax.jvp(jg.chi, (phi,), (phi,))[1]) / chi
    p_T = float(jg.gas.dp_dT(alpha, phi, m.delta_star))
    xi = float(jg.gas.dp_dn(alpha, phi, m.delta_star))
    g, t = gt._series_pair(m.a, m.da, jnp.float64)
    u, w = collision_moments._laguerre_rule(6, 1.0)
    F, dF, s_T = gt._shape(g, t, jnp.asarray(u))
    src_T, src_n, _, _ = gt.transfer_moments(alpha, m.delta_star, m.a, m.da, 1)
    res_T = 0.5 * float(jnp.sum(w * (p_T * (F - dF) - s_T))) + 2 / math.pi * y * float(src_T[0])
    res_n = 0.5 * float(jnp.sum(w * ((xi - 1) * F - xi * dF)))
    res_n += 2 / math.pi * y * grad * float(src_n[0])
    assert 0 < abs(res_T) < 1e-2 * 0.5 * (p_T - 1) and 0 < abs(res_n) < 1e-2 * 0.5 * (xi - 1)


@pytest.mark.slow  # compiles new orders; .ci/run runs it
def test_elastic_enskog_conductivity_beyond_first_sonine():
    """α = 1, K = 2, 3: the Sonine series multiplies only the kinetic-like part, as in
    Chapman and Cowling's form of Enskog's λ (their 1.025 factor in d = 3): κ*[K] =
    r_K (1/χ)(1 + 3φχ/2)² + (4/π)φ²χ with r_K = κ*[K]/κ*[1] of the dilute gas (39/38 at
    K = 2), to 1e-12 at φ = 0.1, 0.3 (measured κ[K]/κ[1] at φ = 0.2: 1.025044, 1.027690)."""
    phis = jnp.array([0.0, 0.1, 0.3])
    for K in (2, 3):
        out = jax.vmap(lambda x, K=K: gt.heat_flux(1.0, K=K, P=1, phi=x))(phis)
        ratio = float(out.kappa[0])
        for k, phi in enumerate(phis.tolist()[1:], start=1):
            total, kinetic, bulk = _enskog_hard_disks(phi)
            expected = ratio * (total - bulk) + bulk
            assert float(out.kappa[k]) == pytest.approx(expected, rel=1e-12)
            assert float(out.kappa_1[k]) == pytest.approx(total, rel=1e-12)
    assert ratio == pytest.approx(1.029096, abs=1e-6)


@pytest.mark.parametrize("alpha, ds", [(0.8, 0.3), (0.5, 0.6), (1.0, 0.2), (0.3, 0.5)])
def test_first_sonine_transfer_moments_in_closed_form(alpha, ds):
    """Maxwellian f^(0), K = 1, any Δ*: the moments integrated by hand (x1 on 2x e^{−x²},
    E[x1^n] = Γ(n/2 + 1); y1, x2, y2 Gaussian; q = (1+α)x1/√2 + Δ*), to 1e-12:
    E[(c2² − 1)Δψ_1] = r(3/16)(1+α)²(2α−1) + Δ*[(9/8)(1+α)² − (3/4)(1+α) − 3/16]
                       + (3/4)r(1+α)Δ*² + Δ*³/4                       (𝓚 source of 𝓐),
    E[Δψ_1] = −(3/8)r α(1−α²) + Δ*[(3/2)(1+α)² − 3(1+α) + 3/4] + (3/2)rαΔ*² + Δ*³
                                                                     (𝓚 source of 𝓒),
    Q_1 = (3/4)[r(1+α) + Δ*],   bulk E[Δu(c2² − c1²)] = (1+α) + rΔ*,   r = √(π/2).
    So at K = 1: κ_c* = κ_k*(3/4)φχ[(1+α) + √(2/π)Δ*] + (2/π)φ²χ[(1+α) + √(π/2)Δ*], and the
    sources gain 2√(2/π)φχ·E[(c2² − 1)Δψ_1] and 2√(2/π)φχ(1 + ½φ∂_φ ln χ)·E[Δψ_1]."""
    r = math.sqrt(math.pi / 2)
    src_T, src_n, flux, bulk = gt.transfer_moments(alpha, ds, (), (), 1)
    s_T = r * 3 / 16 * (1 + alpha) ** 2 * (2 * alpha - 1) + 0.75 * r * (1 + alpha) * ds**2
    s_T += ds * (9 / 8 * (1 + alpha) ** 2 - 0.75 * (1 + alpha) - 3 / 16) + ds**3 / 4
    s_n = -3 / 8 * r * alpha * (1 - alpha**2) + 1.5 * r * alpha * ds**2 + ds**3
    s_n += ds * (1.5 * (1 + alpha) ** 2 - 3 * (1 + alpha) + 0.75)
    root = math.sqrt(2 * math.pi)
    assert float(src_T[1]) / root == pytest.approx(s_T, rel=1e-12)
    assert float(src_n[1]) / root == pytest.approx(s_n, rel=1e-12)
    assert float(flux[0]) == pytest.approx(0.75 * (r * (1 + alpha) + ds), rel=1e-12)
    assert float(bulk) == pytest.approx(1 + alpha + r * ds, rel=1e-12)
