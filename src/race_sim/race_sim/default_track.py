"""The project's built-in circuit, generated from a curvature profile (no data file needed).

The centre line is defined by a piecewise-linear curvature profile kappa(s): straights,
constant-radius arcs and linear-curvature (clothoid) transitions between them, so curvature
is continuous. Heading and position follow by integration; the corner angles sum to exactly
2*pi and two straights (one east-west, one north-south) are lengthened or shortened so the
loop closes exactly. Driven counter-clockwise; 12 m wide (6 m each side of the centre line).

Layout (3.37 km): a 793 m main straight (about 900 m with |kappa| < 1e-3) into a
17 m-radius hairpin, a right-hander onto the back section, two fast sweepers (R 160 and
250 m, flat out at 40 m/s), a medium left (R 60 m), a left-right-left chicane (R 30 m), a
left (R 80 m), a 430 m back straight and a medium-fast left (R 110 m) onto the main straight.

Its racing line is computed at load time like every track's (`race_sim.reference`).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Centreline", "centreline", "HALF_WIDTH"]

HALF_WIDTH = 6.0      # m, w_left = w_right

# Elements: ("S", length m) or ("C", angle deg (+ left), radius m, transition length m).
# The two straights marked by _ADJUST are resized to close the loop exactly.
_LAYOUT = (
    ("S", 900.0),             # 0  main straight, heading east  (adjusted: 793 m)
    ("C", 180.0, 17.0, 16.0),  # 1  T1 hairpin
    ("S", 110.0),             # 2
    ("C", -90.0, 45.0, 25.0),  # 3  T2 right, onto the back section (north)
    ("S", 240.0),             # 4
    ("C", 55.0, 160.0, 40.0),  # 5  T3 fast left sweeper
    ("S", 60.0),              # 6
    ("C", -35.0, 250.0, 40.0),  # 7  T4 fast right sweeper
    ("S", 140.0),             # 8
    ("C", 95.0, 60.0, 30.0),   # 9  T5 medium left
    ("S", 220.0),             # 10
    ("C", 35.0, 30.0, 12.0),   # 11 chicane: left
    ("C", -70.0, 30.0, 12.0),  # 12          right
    ("C", 35.0, 30.0, 12.0),   # 13          left
    ("S", 160.0),             # 14
    ("C", 70.0, 80.0, 30.0),   # 15 T6 left
    ("S", 150.0),             # 16 back straight, south         (adjusted: 433 m)
    ("C", 85.0, 110.0, 35.0),  # 17 T7 left onto the main straight
    ("S", 100.0),             # 18
)
_ADJUST = (0, 16)


class Centreline(NamedTuple):
    """Uniformly sampled centre line (numpy). Arrays are [M]; xy is [M, 2]."""
    s: np.ndarray        # arc length (m), k * ds
    xy: np.ndarray       # position (m)
    heading: np.ndarray  # heading (rad), unwrapped
    kappa: np.ndarray    # curvature (1/m), positive = left
    ds: float            # spacing (m)
    length: float        # lap length (m)


def _knots(layout) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-linear curvature knots (s [K], kappa [K]) of a layout."""
    s, k = [0.0], [0.0]
    for el in layout:
        if el[0] == "S":
            s.append(s[-1] + el[1])
            k.append(0.0)
        else:
            _, ang, r, lt = el
            phi, kc = np.deg2rad(abs(ang)), np.sign(ang) / r
            la = phi * r - lt          # angle = |kc| * (la + lt)
            if la < 0:
                raise ValueError(f"corner {el}: transition too long")
            s += [s[-1] + lt, s[-1] + lt + la, s[-1] + 2 * lt + la]
            k += [kc, kc, 0.0]
    return np.asarray(s), np.asarray(k)


def _integrate(s_kn, k_kn, s):
    """Heading and position at arc lengths s (sorted, s[0] = 0) by exact heading and
    trapezoidal position integration on s."""
    kap = np.interp(s, s_kn, k_kn)
    # Heading: exact integral of the piecewise-linear curvature.
    seg = np.diff(s_kn) * 0.5 * (k_kn[1:] + k_kn[:-1])
    th_kn = np.concatenate([[0.0], np.cumsum(seg)])
    j = np.clip(np.searchsorted(s_kn, s, side="right") - 1, 0, len(s_kn) - 2)
    h = s - s_kn[j]
    th = th_kn[j] + h * k_kn[j] + 0.5 * h * (kap - k_kn[j])
    c, sn = np.cos(th), np.sin(th)
    dx = np.diff(s) * 0.5 * (c[1:] + c[:-1])
    dy = np.diff(s) * 0.5 * (sn[1:] + sn[:-1])
    xy = np.stack([np.concatenate([[0.0], np.cumsum(dx)]),
                   np.concatenate([[0.0], np.cumsum(dy)])], axis=-1)
    return xy, th, kap


def _closed_layout(layout=_LAYOUT, adjust=_ADJUST, min_straight: float = 50.0):
    """Layout with the `adjust` straights resized so that the end point meets the start
    (raises ValueError if one would be shorter than min_straight metres)."""
    lay = [list(el) for el in layout]
    for _ in range(2):  # linear in the two lengths: one solve plus one refinement
        s_kn, k_kn = _knots(lay)
        s = np.linspace(0.0, s_kn[-1], int(s_kn[-1] / 0.05) + 1)
        xy, th, _ = _integrate(s_kn, k_kn, s)
        gap = xy[-1] - xy[0]
        dirs = []
        for i in adjust:  # heading along straight i
            s0 = _knots(lay[:i])[0][-1]
            t = np.interp(s0, s, th)
            dirs.append([np.cos(t), np.sin(t)])
        d = np.linalg.solve(np.asarray(dirs).T, -gap)
        for i, di in zip(adjust, d):
            lay[i][1] += di
            if lay[i][1] <= min_straight:
                raise ValueError("layout cannot be closed")
    return [tuple(el) for el in lay]


def centreline(ds: float = 1.0, layout=None) -> Centreline:
    """Centre line of the built-in circuit (or of a closed `layout`, as `_closed_layout`
    returns) sampled at (about) ds metres, start of the first element at s = 0, closed
    exactly (first point not repeated)."""
    s_kn, k_kn = _knots(_closed_layout() if layout is None else layout)
    length = float(s_kn[-1])
    m = max(int(round(length / ds)), 8)
    ds = length / m
    sub = max(int(np.ceil(ds / 0.05)), 1)          # fine integration step <= 5 cm
    s_fine = np.linspace(0.0, length, m * sub + 1)
    xy, th, kap = _integrate(s_kn, k_kn, s_fine)
    # Distribute the (tiny, numerical) closure error linearly along the lap.
    xy = xy - (s_fine / length)[:, None] * (xy[-1] - xy[0])[None, :]
    return Centreline(s=s_fine[:-1:sub], xy=xy[:-1:sub], heading=th[:-1:sub],
                      kappa=kap[:-1:sub], ds=ds, length=length)
