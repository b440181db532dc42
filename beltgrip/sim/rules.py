"""The rules a trial is judged by, apart from the simulator that judges it.

The judge of a trial must not depend on the thing judged: the simulator reads its
success tolerance here, not from the controller, and the controller aims inside it
(`beltgrip.control.controller.HOLD_TOLERANCE_DEG`). No heavy imports: the controller
node loads this without the physics.
"""

from __future__ import annotations

GOAL_TOLERANCE_DEG = 1.0
"""The tolerance on theta_goal that a trial is judged by (the simulator's success; the
paper's Table 6 counts 359.07 deg as the 360 deg goal reached, i.e. within 1 deg). 1 deg:
one pixel (distance_mm / fx = 0.16 mm) seen at a marker ~10 mm from the centroid is
~0.9 deg, the orientation's resolution."""
