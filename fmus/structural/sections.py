"""Beam cross-sections: geometry constants and the quadrature rule over the section.

Two sections are provided:

* :class:`TubeSection` -- the closed thin-walled tube of the paper (Table 1: R = 9.53e-3 m mid-wall
  radius, h = 2.03e-4 m wall).  The wall is the exact annulus R - h/2 <= rho <= R + h/2.
* :class:`RectangleSection` -- the solid rectangle used for the section-3 validation beam
  (A = 1.4661e-3 m2, I = 1.1073e-8 m4, i.e. width 0.154 m along y and height 9.52 mm along z).

Both expose the same attributes, which is all the ANCF element needs:
``A``, ``I_yy`` (= int z^2 dA), ``I_zz`` (= int y^2 dA), quadrature ``y``, ``z``, ``weights`` (npts,),
the circumferential functions ``sin_phi``, ``cos_phi`` at the points (used by the thermal force,
paper Eq. 36), a characteristic size ``size`` [m] (used to scale the section coordinates to O(1)),
and ``kind``.

Quadrature exactness (THEORY_NOTES (a), (f)).  The ANCF strain energy needs section moments of
(y, z) up to degree 4, and the thermal force needs int sin(phi) * (polynomial of degree <= 2) dA.
* Tube: y = rho cos(phi), z = rho sin(phi).  A uniform trapezoidal rule with N_phi points in phi
  integrates trigonometric polynomials of degree < N_phi exactly, and the integrands have degree <= 4,
  so N_phi >= 5 is exact (default 8).  Gauss-Legendre in rho with the Jacobian rho: the integrands are
  polynomials of degree <= 5 in rho (rho^4 from the fourth moments times the Jacobian), so 3 points
  are exact (default 3).
* Rectangle: tensor Gauss-Legendre; degree <= 4 per direction needs 3 points (default 3).
  ``n_gauss=2`` integrates the second moments exactly but not the fourth ones.

The rectangle has no polar angle; its thermal field uses the outer-fibre analogues
``sin_phi -> z / (height/2)`` and ``cos_phi -> y / (width/2)``, so T1 and T2 are the temperature
perturbations at the outer fibres z = +height/2 and y = +width/2 (a linear-through-thickness profile).
"""
from __future__ import annotations

import numpy as np

MIN_PHI_POINTS = 5      # trapezoidal rule exact for the degree-4 trigonometric integrands
MIN_GAUSS_POINTS = 1


def _positive(value, name):
    """Return float(value) or raise ValueError naming the scene key."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number [m], got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive number [m], got {value!r}")
    return v


def _count(value, name, minimum):
    """Return int(value) or raise ValueError naming the parameter."""
    try:
        ok = not isinstance(value, (bool, np.bool_)) and int(value) == value and int(value) >= minimum
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


class TubeSection:
    """Closed thin-walled circular tube (annulus) with a polar quadrature rule.

    Parameters
    ----------
    radius : float
        Mid-wall radius R [m] (scene key ``boom.radius``).
    thickness : float
        Wall thickness h [m] (``boom.thickness``), 0 < h <= 2R (h = 2R: the solid rod of radius 2R, the
        bound the scene and the thermal kernel take too).
    n_phi : int
        Number of uniformly spaced angles phi_j = 2 pi j / n_phi (>= 5; exact for the ANCF integrands).
    n_radial : int
        Gauss-Legendre points across the wall on [R - h/2, R + h/2] (3 is exact, 1 has a
        relative error ~ (h/R)^2 in the second moments).

    Attributes
    ----------
    A : float
        Area pi (R_o^2 - R_i^2) = 2 pi R h [m2].
    I_yy, I_zz : float
        int z^2 dA = int y^2 dA = pi (R_o^4 - R_i^4) / 4 [m4].
    y, z, weights : ndarray (npts,)
        Quadrature points [m] and weights [m2] (sum(weights) == A).
    sin_phi, cos_phi : ndarray (npts,)
        sin(phi), cos(phi) at the points (Eq. 36 uses T1 sin(phi) + T2 cos(phi)).
    size : float
        Outer radius [m], the scale of y and z.
    """

    kind = "tube"

    def __init__(self, radius, thickness, n_phi=8, n_radial=3):
        R = _positive(radius, "boom.radius")
        h = _positive(thickness, "boom.thickness")
        if h > 2.0 * R:
            raise ValueError(f"boom.thickness must be <= 2 * boom.radius = {2.0 * R} m, got {thickness!r}")
        n_phi = _count(n_phi, "section.n_phi", MIN_PHI_POINTS)
        n_radial = _count(n_radial, "section.n_radial", MIN_GAUSS_POINTS)
        self.radius, self.thickness = R, h
        self.n_phi, self.n_radial = n_phi, n_radial
        r_i, r_o = R - 0.5 * h, R + 0.5 * h
        self.A = np.pi * (r_o**2 - r_i**2)
        self.I_yy = self.I_zz = 0.25 * np.pi * (r_o**4 - r_i**4)
        self.size = r_o

        phi = 2.0 * np.pi * np.arange(n_phi) / n_phi
        g, gw = np.polynomial.legendre.leggauss(n_radial)
        rho = R + 0.5 * h * g
        w_rho = 0.5 * h * gw * rho                       # Jacobian rho of dA = rho drho dphi
        PHI, RHO = np.meshgrid(phi, rho, indexing="ij")
        self.weights = (np.full(n_phi, 2.0 * np.pi / n_phi)[:, None] * w_rho[None, :]).ravel()
        self.sin_phi = np.sin(PHI).ravel()
        self.cos_phi = np.cos(PHI).ravel()
        self.y = (RHO * np.cos(PHI)).ravel()
        self.z = (RHO * np.sin(PHI)).ravel()

    def __repr__(self):
        return (f"TubeSection(radius={self.radius!r}, thickness={self.thickness!r}, "
                f"n_phi={self.n_phi}, n_radial={self.n_radial})")


class RectangleSection:
    """Solid rectangle, width along y and height along z, with a tensor Gauss rule.

    Parameters
    ----------
    width : float
        Extent along the section y axis [m] (``boom.width``).
    height : float
        Extent along the section z axis [m] (``boom.height``); bending in the x-z plane uses
        I_yy = width * height^3 / 12.
    n_gauss : int
        Gauss-Legendre points per direction (3 integrates the fourth moments exactly).

    Attributes
    ----------
    A, I_yy, I_zz, y, z, weights, size
        As for :class:`TubeSection`; size = half the diagonal [m].
    sin_phi, cos_phi : ndarray (npts,)
        Outer-fibre analogues z / (height/2) and y / (width/2): T1 (T2) is the temperature
        perturbation at z = +height/2 (y = +width/2), varying linearly across the section.
    """

    kind = "rectangle"

    def __init__(self, width, height, n_gauss=3):
        b = _positive(width, "boom.width")
        t = _positive(height, "boom.height")
        n_gauss = _count(n_gauss, "section.n_gauss", MIN_GAUSS_POINTS)
        self.width, self.height, self.n_gauss = b, t, n_gauss
        self.A = b * t
        self.I_yy = b * t**3 / 12.0
        self.I_zz = t * b**3 / 12.0
        self.size = 0.5 * np.hypot(b, t)
        g, gw = np.polynomial.legendre.leggauss(n_gauss)
        Y, Z = np.meshgrid(0.5 * b * g, 0.5 * t * g, indexing="ij")
        self.weights = np.outer(0.5 * b * gw, 0.5 * t * gw).ravel()
        self.y, self.z = Y.ravel(), Z.ravel()
        self.sin_phi = self.z / (0.5 * t)
        self.cos_phi = self.y / (0.5 * b)

    @classmethod
    def from_area_and_inertia(cls, area, inertia, n_gauss=3):
        """Rectangle with the given A [m2] and I_yy = width height^3 / 12 [m4] (section-3 beam)."""
        A = _positive(area, "boom.area")
        I = _positive(inertia, "boom.area_moment")
        height = np.sqrt(12.0 * I / A)
        return cls(A / height, height, n_gauss=n_gauss)

    def __repr__(self):
        return f"RectangleSection(width={self.width!r}, height={self.height!r}, n_gauss={self.n_gauss})"
