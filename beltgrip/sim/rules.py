"""The rules a trial is judged by, apart from the simulator that judges it.

The judge of a trial must not depend on the thing judged: the simulator reads its
success tolerance here, not from the controller, and the controller aims inside it
(`beltgrip.control.controller.HOLD_TOLERANCE_DEG`); both run at the paper's loop rate
(LOOP_RATE_HZ), which the simulator steps a trial at. No heavy imports: the controller
node loads this without the physics.
"""

from __future__ import annotations

GOAL_TOLERANCE_DEG = 1.0
"""The tolerance on theta_goal that a trial is judged by (the simulator's success; the
paper's Table 6 counts 359.07 deg as the 360 deg goal reached, i.e. within 1 deg). 1 deg:
one pixel (distance_mm / fx = 0.16 mm) seen at a marker ~10 mm from the centroid is
~0.9 deg, the orientation's resolution."""

LOOP_RATE_HZ = 43.6
"""The paper's loop rate, Proposed method (section VI-C): one frame in, one command out.
One home, because the simulator steps a trial at it and the controller assumes it for a
first frame; if the two disagreed, a lock-step run would not be the paper's experiment.
It is not the hand file's `[camera] fps` (90 there): the camera delivers faster than
capture, perception and control together kept up with, and 43.6 Hz is the rate the
paper measured for that whole loop. On hardware the controller takes dt from the
observation stamps, so this only paces the simulator and seeds the first dt."""

CONTROL_PERIOD_S = 1 / LOOP_RATE_HZ
"""One frame of the loop at LOOP_RATE_HZ (~22.9 ms)."""
