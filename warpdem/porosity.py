"""Porosity of a sub-box of a packing from sphere-box intersection volumes.

The wall layer of a walled sample is looser than its interior; ``interior_porosity`` measures
the packing inside the box shrunk by a margin on every side (summary key
``porosity_interior``, docs/triaxial.md). Each sphere contributes the volume it has inside
the sub-box:

    V(ball ∩ [x0,x1] x [y0,y1] x [z0,z1]) = sum over the 8 corners (i, j, k) of
        (-1)^(i+j+k) W(x_i, y_j, z_k),    W(a, b, c) = V(ball ∩ {x >= a, y >= b, z >= c}),

(the indicator of [x0, x1) is 1[x >= x0] - 1[x >= x1], multiplied over the axes).
W is the integral over z of the area of a disk section of radius rho = sqrt(R^2 - z^2) with
the quadrant {x >= a, y >= b}, which is closed form (``_quadrant_area``). The z integral is
done with Gauss-Legendre quadrature on the pieces between the heights where the section's
shape changes (rho = |a|, |b|, sqrt(a^2 + b^2)), after a change of variable that smooths
the section area's (z - z_break)^(3/2) behaviour at the piece ends; its error is below 1e-11
of the sphere volume
(tests/test_porosity.py checks caps, wedges and octants against closed forms).
"""

import numpy as np

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(48)


def _segment_integral(x, rho):
    """Antiderivative of sqrt(rho^2 - x^2) for |x| <= rho."""
    x = np.clip(x, -rho, rho)
    return 0.5 * (x * np.sqrt(np.maximum(rho * rho - x * x, 0.0)) +
                  rho * rho * np.arcsin(np.where(rho > 0, x / np.where(rho > 0, rho, 1), 0)))


def _quadrant_area(a, b, rho):
    """Area of the disk |(x, y)| <= rho with x >= a and y >= b (arrays broadcast) [m^2]."""
    a, b, rho = np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float),
                                    np.asarray(rho, float))
    lo = np.maximum(a, -rho)
    hi = rho
    xb = np.sqrt(np.maximum(rho * rho - b * b, 0.0))
    cut = np.abs(b) < rho
    # |x| < xb: the chord is above y = -h, so y runs from b to h (length h - b);
    # |x| > xb with b < 0: the whole chord, length 2 h; with b >= 0: nothing.
    inner_lo = np.where(cut, np.maximum(lo, -xb), 0.0)
    inner_hi = np.where(cut, np.minimum(hi, xb), 0.0)
    inner = np.where(inner_hi > inner_lo,
                     _segment_integral(inner_hi, rho) - _segment_integral(inner_lo, rho)
                     - b * (inner_hi - inner_lo), 0.0)
    full = 2.0 * (_segment_integral(hi, rho) - _segment_integral(np.minimum(lo, hi), rho))
    full_inner = np.where(inner_hi > inner_lo, 2.0 * (_segment_integral(inner_hi, rho) -
                                                      _segment_integral(inner_lo, rho)), 0.0)
    outer = np.where(b < 0, np.where(cut, full - full_inner, full), 0.0)
    area = np.where(cut, inner, 0.0) + outer
    return np.where((hi > lo) & (b < rho), area, 0.0)


def _octant_volume(a, b, c, radius):
    """W(a, b, c): volume of the ball of ``radius`` at the origin with x >= a, y >= b, z >= c
    (arrays of one length; infinite bounds allowed) [m^3]."""
    r = radius
    a = np.clip(a, -2 * r, 2 * r)
    b = np.clip(b, -2 * r, 2 * r)
    z0 = np.clip(c, -r, r)
    # heights where the section radius crosses |a|, |b| and the quadrant corner
    breaks = [z0, r]
    for level in (np.abs(a), np.abs(b), np.hypot(a, b)):
        zb = np.sqrt(np.maximum(r * r - level * level, 0.0))
        breaks.append(np.clip(zb, z0, r))
        breaks.append(np.clip(-zb, z0, r))
    edges = np.sort(np.stack(breaks), axis=0)
    total = np.zeros_like(r)
    # z = lo + (hi - lo) s(t), s = 3 t^2 - 2 t^3: the (z - z_break)^(3/2) behaviour of the
    # section area at the piece ends becomes smooth in t
    t = 0.5 * (1.0 + _NODES[:, None])
    shape = t * t * (3.0 - 2.0 * t)
    slope = 6.0 * t * (1.0 - t)
    for lo, hi in zip(edges[:-1], edges[1:]):
        z = lo + (hi - lo) * shape
        rho = np.sqrt(np.maximum(r * r - z * z, 0.0))
        area = _quadrant_area(a, b, rho)
        total += 0.5 * (hi - lo) * np.sum(_WEIGHTS[:, None] * slope * area, axis=0)
    return total


def volume_in_box(centres, radii, lower, upper) -> np.ndarray:
    """Volume [m^3] of each sphere inside the box [lower, upper]."""
    centres = np.asarray(centres, float)
    radii = np.asarray(radii, float)
    lower = np.asarray(lower, float)
    upper = np.asarray(upper, float)
    volume = 4.0 / 3.0 * np.pi * radii**3
    inside = np.all((centres - radii[:, None] >= lower) & (centres + radii[:, None] <= upper),
                    axis=1)
    outside = np.any((centres + radii[:, None] <= lower) | (centres - radii[:, None] >= upper),
                     axis=1)
    out = np.where(inside, volume, 0.0)
    cut = ~inside & ~outside
    if np.any(cut):
        rel_lo = lower - centres[cut]
        rel_hi = upper - centres[cut]
        r = radii[cut]
        total = np.zeros(len(r))
        for i in (0, 1):
            for j in (0, 1):
                for k in (0, 1):
                    a = (rel_lo, rel_hi)[i][:, 0]
                    b = (rel_lo, rel_hi)[j][:, 1]
                    c = (rel_lo, rel_hi)[k][:, 2]
                    total += (-1) ** (i + j + k) * _octant_volume(a, b, c, r)
        out[cut] = total
    return out


def interior_porosity(centres, radii, lower, upper, margin: float) -> float:
    """Porosity [-] of the box [lower + margin, upper - margin]."""
    lo = np.asarray(lower, float) + margin
    hi = np.asarray(upper, float) - margin
    if np.any(hi <= lo):
        return float("nan")
    solid = float(np.sum(volume_in_box(centres, radii, lo, hi)))
    return 1.0 - solid / float(np.prod(hi - lo))
