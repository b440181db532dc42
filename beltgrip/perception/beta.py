"""beta_l(t), beta_r(t): how far the object turns before the contact switches (paper V-B).

"The angle between the line connecting the present and next contact points and the belt
(the vertical line)", drawn as the orange arc of Fig. 8(c).
"""

from __future__ import annotations

import math

import numpy as np


def beta_angle(p_c: np.ndarray, p_n: np.ndarray) -> float:
    """beta = angle between p_n - p_c and the belt direction (hand Y), in [0, pi/2] rad.

    Pivoting on p_c, the next vertex p_n reaches the belt line after exactly this rotation
    (the segment p_c p_n becomes vertical), so beta = 0 at the switch of contacts. The
    belt's sense (up or down) does not matter, hence |dy|. beta is 0 for coincident
    points (no information: the controller must then go slowly, which 0 makes it do).
    """
    dx = abs(float(p_n[0]) - float(p_c[0]))
    dy = abs(float(p_n[1]) - float(p_c[1]))
    if dx == 0.0 and dy == 0.0:
        return 0.0
    return math.atan2(dx, dy)
