"""Each BSDF's sampler draws what its pdf says (Mitsuba's chi-square test, tests/test_bsdf.py of
Mitsuba 3: the sphere binned in (theta, phi), observed sample counts against the pdf
integrated over each bin, bins with expected counts below 5 pooled, Sidak-corrected
significance 1 %)."""

from __future__ import annotations

import numpy as np
import pytest

from helpers.bsdf_cases import CASES, row_and_code, unit, viewers
from lightnet.scene import bsdfs

N_SAMPLES = 400_000
N_THETA, N_PHI, SUB = 20, 40, 12   # bins, and quadrature points per bin side
# Bins in theta rather than cos theta: a narrow lobe about a pole (light refracted at normal
# incidence) then spans several quadrature points instead of one.
SIGNIFICANCE = 0.01
N_TESTS = sum(len(viewers(c[1])) for c in CASES)


def _chi2_p_value(observed: np.ndarray, expected: np.ndarray) -> float:
    order = np.argsort(expected)
    obs, exp = observed[order].astype(float), expected[order]
    # Pool the smallest bins until the pool's expectation reaches 5 (as Mitsuba's chi2 does).
    pool_o = pool_e = 0.0
    keep_o, keep_e = [], []
    for o, e in zip(obs, exp):
        if e < 5 and pool_e < 5:
            pool_o += o
            pool_e += e
            continue
        keep_o.append(o)
        keep_e.append(e)
    if pool_e > 0:
        keep_o.append(pool_o)
        keep_e.append(pool_e)
    o, e = np.array(keep_o), np.array(keep_e)
    stat = float(np.sum((o - e) ** 2 / e))
    dof = len(o) - 1
    try:
        from scipy.stats import chi2
        return float(chi2.sf(stat, dof))
    except ImportError:   # Wilson-Hilferty: the chi-square's cube root is nearly normal
        import math
        z = ((stat / dof) ** (1 / 3) - (1 - 2 / (9 * dof))) / math.sqrt(2 / (9 * dof))
        return 0.5 * math.erfc(z / math.sqrt(2))


def _expected_counts(code, row, wo) -> np.ndarray:
    """N_SAMPLES times the pdf integrated over each (theta, phi) bin (midpoint rule, SUB^2 points)."""
    th = (np.arange(N_THETA * SUB) + 0.5) / (N_THETA * SUB) * np.pi
    ph = (np.arange(N_PHI * SUB) + 0.5) / (N_PHI * SUB) * 2 * np.pi
    tt, pp = np.meshgrid(th, ph, indexing="ij")
    s = np.sin(tt)
    wi = np.stack([s * np.cos(pp), s * np.sin(pp), np.cos(tt)], axis=-1).reshape(-1, 3)
    dens = bsdfs.pdf(code, row, wi, np.tile(wo, (len(wi), 1))).reshape(tt.shape) * s
    cell = (np.pi / (N_THETA * SUB)) * (2 * np.pi / (N_PHI * SUB))
    return dens.reshape(N_THETA, SUB, N_PHI, SUB).sum(axis=(1, 3)) * cell * N_SAMPLES


def _observed_counts(wi: np.ndarray) -> np.ndarray:
    ci = np.clip((np.arccos(np.clip(wi[:, 2], -1, 1)) / np.pi * N_THETA).astype(int), 0, N_THETA - 1)
    phi = np.mod(np.arctan2(wi[:, 1], wi[:, 0]), 2 * np.pi)
    pi_ = np.clip((phi / (2 * np.pi) * N_PHI).astype(int), 0, N_PHI - 1)
    return np.bincount(ci * N_PHI + pi_, minlength=N_THETA * N_PHI).reshape(N_THETA, N_PHI)


@pytest.mark.parametrize("case_id,kind,kw", CASES, ids=[c[0] for c in CASES])
def test_sampling_matches_pdf(case_id, kind, kw):
    row, code = row_and_code(kind, kw)
    threshold = 1 - (1 - SIGNIFICANCE) ** (1 / N_TESTS)
    for name, wo in viewers(kind).items():
        w = unit(wo)
        u = np.random.default_rng(7).random((N_SAMPLES, 3))
        wi, weight, pdf, delta = bsdfs.sample(code, row, np.tile(w, (N_SAMPLES, 1)), u)
        ok = (pdf > 0) & ~delta & (weight.max(axis=1) > 0)   # delta lobes and failed samples are not in the pdf
        observed = _observed_counts(wi[ok])
        expected = _expected_counts(code, row, w)
        # The pdf integrates to the non-delta, successful share of the samples.
        assert abs(expected.sum() - ok.sum()) < 0.01 * N_SAMPLES, (case_id, name, expected.sum(), ok.sum())
        p = _chi2_p_value(observed.ravel(), expected.ravel())
        assert p > threshold, f"{case_id} seen from {name}: chi-square p = {p:.3g} (threshold {threshold:.3g})"


def test_the_test_rejects_a_wrong_sampler():
    """The same test fails when the pdf belongs to another roughness."""
    row, code = row_and_code("roughconductor", dict(alpha=0.3))
    other = bsdfs.parameter_row("roughconductor", alpha=0.36)
    w = unit(viewers("roughconductor")["oblique"])
    u = np.random.default_rng(7).random((N_SAMPLES, 3))
    wi, weight, pdf, delta = bsdfs.sample(code, row, np.tile(w, (N_SAMPLES, 1)), u)
    ok = (pdf > 0) & (weight.max(axis=1) > 0)
    p = _chi2_p_value(_observed_counts(wi[ok]).ravel(), _expected_counts(code, other, w).ravel())
    assert p < 1e-6
