"""atan2, acos, sin and cos from IEEE-754 arithmetic alone, equal to the bit on every CPU.

NumPy picks its transcendental kernels by CPU at run time (``np.arctan2`` differs by an
ulp between AVX2 and AVX-512 machines) and the C library picks FMA or non-FMA variants of
``atan2``/``sin``/``cos`` the same way. Every quantity that feeds a decision of the twin
(a tracked heading, ARK's bit, a controller's angle, a start pose) is computed here
instead, from ``+ - * /`` and ``sqrt`` only, which IEEE-754 rounds correctly on every
machine. The scalar functions (plain floats, for per-tick code) and the ``*_array`` ones
(NumPy) perform the same operations in the same order and agree to the bit (tested);
``controllers/c/portable_math.h`` is the same again in C, built with
``-ffp-contract=off``. Accuracy: within 2 ulp of the correctly rounded result (tested).

Method: atan by two argument reductions (to [0, 1], then to |u| <= tan(pi/12) by the
addition formula about pi/6) and its Taylor series to u**29; sin and cos by a three-part
Cody-Waite reduction modulo pi/2 and their Taylor series to r**19 and r**20. Reductions
hold for |x| < 1e5 rad; larger angles are refused (ValueError), NaN and inf give NaN.
"""

from __future__ import annotations

import math

import numpy as np

PI = 3.141592653589793
HALF_PI = 1.5707963267948966
SIXTH_PI = 0.5235987755982989  # pi/6 correctly rounded (math.pi / 6 is an ulp below)
SQRT3 = 1.7320508075688772
TAN_PI_12 = 0.2679491924311227  # 2 - sqrt(3)
TWO_OVER_PI = 0.6366197723675814
# pi/2 in three parts of 33, 33 and 53 bits: k * part is exact for |k| < 2**20.
_PIO2_1 = 1.5707963267341256
_PIO2_2 = 6.077100506303966e-11
_PIO2_3 = 2.0222662487959506e-21
MAX_ANGLE_RAD = 1.0e5

# Taylor coefficients, highest order first (Horner), each the nearest double.
_ATAN = tuple((-1.0) ** n / (2 * n + 1) for n in range(14, 0, -1))  # u**3 ... u**29
_SIN = tuple((-1.0) ** k / math.factorial(2 * k + 1) for k in range(9, 0, -1))  # r**3..r**19
_COS = tuple((-1.0) ** k / math.factorial(2 * k) for k in range(10, 0, -1))  # r**2 .. r**20


def _poly(z, coefficients):
    """Horner sum c[0] z**(m-1) + ... + c[m-1] for a float or an array ``z``."""
    p = coefficients[0]
    for c in coefficients[1:]:
        p = p * z + c
    return p


def _atan_small(u):
    """atan(u) for |u| <= tan(pi/12): u + u z q(z), z = u**2."""
    z = u * u
    return u + u * (z * _poly(z, _ATAN))


def _atan_unit(t: float) -> float:
    """atan(t) for t in [0, 1]."""
    if t > TAN_PI_12:
        return SIXTH_PI + _atan_small((t * SQRT3 - 1.0) / (t + SQRT3))
    return _atan_small(t)


def atan2(y: float, x: float) -> float:
    """The angle of (x, y) in [-pi, pi], as math.atan2 but the same on every CPU."""
    ax, ay = abs(x), abs(y)
    if ax != ax or ay != ay:
        return math.nan
    swap = ay > ax
    big, small = (ay, ax) if swap else (ax, ay)
    r = 0.0 if big == 0.0 else _atan_unit(small / big)
    if r != r:
        return math.nan
    if swap:
        r = HALF_PI - r
    if math.copysign(1.0, x) < 0.0:
        r = PI - r
    return math.copysign(r, y)


def acos(x: float) -> float:
    """arccos of x in [-1, 1] (NaN outside), the same on every CPU."""
    if not -1.0 <= x <= 1.0:
        return math.nan
    return atan2(math.sqrt((1.0 - x) * (1.0 + x)), x)


def _reduce(x: float) -> tuple[float, int]:
    """r = x - k pi/2 with |r| <= pi/4 (about), and k mod 4."""
    if abs(x) > MAX_ANGLE_RAD:
        raise ValueError(f"angle {x!r} rad lies outside +-{MAX_ANGLE_RAD:g} rad")
    k = float(round(x * TWO_OVER_PI))
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    return r, int(k) % 4


def sin_cos(x: float) -> tuple[float, float]:
    """(sin x, cos x), the same on every CPU; |x| <= 1e5 rad."""
    if not math.isfinite(x):
        return math.nan, math.nan
    r, quadrant = _reduce(x)
    z = r * r
    s = r + r * (z * _poly(z, _SIN))
    c = 1.0 + z * _poly(z, _COS)
    return ((s, c), (c, -s), (-s, -c), (-c, s))[quadrant]


def sin(x: float) -> float:
    """sin x, the same on every CPU."""
    return sin_cos(x)[0]


def cos(x: float) -> float:
    """cos x, the same on every CPU."""
    return sin_cos(x)[1]


def atan2_array(y, x) -> np.ndarray:
    """Element-wise atan2 of arrays, equal to the bit to ``atan2`` on each pair."""
    y = np.asarray(y, dtype=float)
    x = np.asarray(x, dtype=float)
    ax, ay = np.abs(x), np.abs(y)
    swap = ay > ax
    big = np.where(swap, ay, ax)
    small = np.where(swap, ax, ay)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.where(big == 0.0, 0.0, small / np.where(big == 0.0, 1.0, big))
        near = np.where(t > TAN_PI_12, (t * SQRT3 - 1.0) / (t + SQRT3), t)
        r = _atan_small(near)
        r = np.where(t > TAN_PI_12, SIXTH_PI + r, r)
        r = np.where(swap, HALF_PI - r, r)
        r = np.where(np.signbit(x), PI - r, r)
    # NaN in, or NaN on the way (inf / inf), gives one NaN, as atan2 and portable_math.h
    return np.where(np.isnan(r) | np.isnan(x) | np.isnan(y), np.nan, np.copysign(r, y))


def sin_cos_array(x) -> tuple[np.ndarray, np.ndarray]:
    """Element-wise (sin x, cos x), equal to the bit to ``sin_cos`` on each element."""
    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    if np.any(np.abs(x[finite]) > MAX_ANGLE_RAD):
        raise ValueError(f"an angle lies outside +-{MAX_ANGLE_RAD:g} rad")
    x0 = np.where(finite, x, 0.0)
    k = np.rint(x0 * TWO_OVER_PI)
    r = ((x0 - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    quadrant = k.astype(np.int64) % 4
    z = r * r
    s = r + r * (z * _poly(z, _SIN))
    c = 1.0 + z * _poly(z, _COS)
    sin_x = np.choose(quadrant, [s, c, -s, -c])
    cos_x = np.choose(quadrant, [c, -s, -c, s])
    return np.where(finite, sin_x, np.nan), np.where(finite, cos_x, np.nan)


def hypot(dx: float, dy: float) -> float:
    """sqrt(dx*dx + dy*dy) of two floats (the C library's hypot differs by platform)."""
    return math.sqrt(dx * dx + dy * dy)


def hypot_array(dx, dy) -> np.ndarray:
    """Element-wise sqrt(dx*dx + dy*dy) (no overflow care: lengths in metres)."""
    dx = np.asarray(dx, dtype=float)
    dy = np.asarray(dy, dtype=float)
    return np.sqrt(dx * dx + dy * dy)


def solve_small(a, b) -> np.ndarray:
    """x with a x = b for a small square ``a`` (n <= 8), by Gaussian elimination with
    partial pivoting in plain floats: LAPACK's kernels are picked by CPU."""
    m = [[float(v) for v in row] for row in np.asarray(a, dtype=float)]
    rhs = [float(v) for v in np.asarray(b, dtype=float)]
    n = len(rhs)
    if n > 8 or any(len(row) != n for row in m):
        raise ValueError(f"solve_small: expected a square system of at most 8, got {n}")
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(m[r][col]))
        if m[pivot][col] == 0.0:
            raise np.linalg.LinAlgError("solve_small: singular matrix")
        m[col], m[pivot] = m[pivot], m[col]
        rhs[col], rhs[pivot] = rhs[pivot], rhs[col]
        for r in range(col + 1, n):
            f = m[r][col] / m[col][col]
            for k in range(col, n):
                m[r][k] -= f * m[col][k]
            rhs[r] -= f * rhs[col]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        acc = rhs[r]
        for k in range(r + 1, n):
            acc -= m[r][k] * x[k]
        x[r] = acc / m[r][r]
    return np.array(x)
