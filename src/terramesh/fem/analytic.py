"""Exact solutions the FE solver is verified against (tension positive, z up, SI units).

- :func:`confined_column`: a laterally confined layer under its own weight (flat top at
  ``H``, fixed base at 0, rollers on the sides).
- :func:`savage_ridge`: W. Z. Savage, H. S. Swolfs & P. S. Powers (1985), "Gravitational
  stresses in long symmetric ridges and valleys", Int. J. Rock Mech. Min. Sci. 22(5),
  291–302; formulas as programmed in the public-domain USGS Open-File Report 84-827
  ("RVT", Savage, Powers & Swolfs 1984). Plane strain, gravity only (no tectonic stress).
- :func:`tectonic_surface_stress`: the tectonic part of W. Z. Savage & H. S. Swolfs (1986),
  "Tectonic and gravitational stress in long symmetric ridges and valleys", J. Geophys. Res.
  91(B3), 3677–3685: a uniform far-field horizontal stress ``ts`` in the same body, traction
  free on the surface; by linearity the total is this plus :func:`savage_ridge`.
"""

from __future__ import annotations

import numpy as np


def confined_column(z, *, H: float, rho: float, g: float, lam: float, mu: float):
    """Displacement ``uz`` (m) and stresses (Pa) of the confined column at heights ``z``.

    ``uz = -(rho g / M) (H z - z^2 / 2)`` with ``M = lam + 2 mu``;
    ``szz = -rho g (H - z)``; ``sxx = syy = lam / M * szz`` (= nu / (1 - nu) szz).
    Returns (uz, sxx, szz).
    """
    z = np.asarray(z, float)
    M = lam + 2 * mu
    uz = -(rho * g / M) * (H * z - 0.5 * z * z)
    szz = -rho * g * (H - z)
    return uz, lam / M * szz, szz


def ridge_map(w, a: float, b: float):
    """Savage's conformal map ``z = w + a b / (w - i a)`` of the lower half w-plane (v <= 0)
    onto the body under the ridge (b > 0) or valley (b < 0) of half-width ~a, height b."""
    return w + a * b / (w - 1j * a)


def ridge_profile(x, a: float, b: float, iterations: int = 60):
    """Surface elevation of the ridge at ``x`` (the image of the real axis), by Newton on
    ``x(u) = u + a b u / (u^2 + a^2)`` (monotone for |b| / a < 8)."""
    x = np.asarray(x, float)
    u = x.copy()
    for _ in range(iterations):
        q = u * u + a * a
        f = u + a * b * u / q - x
        df = 1 + a * b * (a * a - u * u) / (q * q)
        u = u - f / df
    return a * a * b / (u * u + a * a)


def ridge_invert(x, y, a: float, b: float, iterations: int = 80):
    """w with ``ridge_map(w) = x + i y``, by Newton from ``w = z`` (points in the body)."""
    z = np.asarray(x, float) + 1j * np.asarray(y, float)
    w = z.copy() - 0j
    for _ in range(iterations):
        f = ridge_map(w, a, b) - z
        df = 1 - a * b / (w - 1j * a) ** 2
        w = w - f / df
        w = np.where(w.imag > 0, w.real + 0j, w)  # stay in the lower half-plane
    return w


def savage_ridge(w, *, a: float, b: float, nu: float, rho_g: float):
    """Savage (1985) plane-strain gravity stresses at the image of ``w`` (Im w <= 0).

    Coordinates: x across the ridge, y up (the far-field surface is y = 0; the crest is
    (0, b) at w = 0). Returns (x, y, sxx, syy, sxy) with tension positive; far from the
    ridge, syy -> rho_g y and sxx -> nu / (1 - nu) rho_g y (lateral confinement).
    """
    w = np.asarray(w, complex)
    i = 1j
    ai = i * a
    s0 = rho_g * b
    k = 1 - nu
    wa = w - ai
    z = ridge_map(w, a, b)
    y = z.imag
    dz = (wa**2 - a * b) / wa**2  # z'(w)
    # phi at w = -ia, and a(w), b(w) of the paper's equations 3, 4 and 7.
    phi_a = -s0 * ((4 * a + b) * k + b) / (8 * k * (2 * a + b))
    aw = -(i * (4 * a + b) / (8 * wa) + a * b * (w - 3 * ai) / (8 * k * wa**3))
    phi = -aw * s0 / dz + a * b * phi_a / (dz * wa**2)
    # phi'(w) (equation 5).
    daw = i * (4 * a + b) / (8 * wa**2) + 2 * a * b / (8 * k * wa**3) - 6 * i * a * a * b / (8 * k * wa**4)
    dphi = -s0 * daw / dz - 2 * a * b * (phi + phi_a) / (dz * wa**3)
    bw = -s0 * (i * (4 * a + b) / (8 * wa) + (1 - 2 * nu) * a * b * (w - 3 * ai) / (8 * k * wa**3))
    wb = w + ai
    near = np.abs(wb) < 1e-9 * a  # w = -ia: the limit of the last term (Taylor expansion)
    wb_safe = np.where(near, 1.0, wb)
    d2phi = -(2 * phi / wa**2 + 4 * dphi / wa + s0 * i * a * a * b / (2 * k * wa**5)) / dz
    psi2 = np.where(near, 0.5 * a * b * d2phi, a * b * dphi / wb_safe - a * b * (phi - phi_a) / wb_safe**2)
    psi = -(w * dphi + bw + phi + psi2) / dz
    # Kolosov–Muskhelishvili sums and differences, plus the gravity terms.
    s_sum = 4 * phi.real + rho_g * y / k
    s_dif = 2 * (np.conj(z) * dphi / dz + psi)
    dif = s_dif.real + rho_g * y * (1 - 2 * nu) / k
    sxy = 0.5 * s_dif.imag
    sxx = 0.5 * (s_sum - dif)
    syy = 0.5 * (s_sum + dif)
    return z.real, y, sxx, syy, sxy


def tectonic_surface_stress(x, *, a: float, b: float, ts: float) -> np.ndarray:
    """Surface-parallel stress (Pa) at the surface points of abscissa ``x`` of the ridge or
    valley under a far-field horizontal stress ``ts`` (Pa, tension positive), gravity apart.

    Kolosov–Muskhelishvili potentials in the lower half w-plane mapped by
    :func:`ridge_map` (``ω(w) = w + ab / (w - ia)``): with ``φ(w) = Γ w + φ0(w)``, ``Γ = ts / 4``,
    the traction-free condition on the real axis gives ``φ0`` as minus the principal part at
    ``w = ia`` of ``ω(w) φ'(w̄)‾ / ω'(w̄)‾``, i.e. ``φ0(w) = -ab K / (w - ia)`` with
    ``K = 2 a Γ / (2 a + b)``. On the traction-free surface the tangential stress is
    ``σxx + σyy = 4 Re(φ'(w) / ω'(w))``: at the crest ``ts a (2a - b) / ((2a + b)(a + b))``
    (0.4 ts for b / a = 0.5; a valley concentrates it: 1.714 ts for b / a = -0.25).
    """
    x = np.asarray(x, float)
    u = ridge_invert(x, ridge_profile(x, a, b), a, b).real + 0j  # on the surface: w real
    gam = ts / 4.0
    K = 2 * a * gam / (2 * a + b)
    dphi = gam + a * b * K / (u - 1j * a) ** 2
    dom = 1 - a * b / (u - 1j * a) ** 2
    return 4 * (dphi / dom).real
