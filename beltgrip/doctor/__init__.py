"""`beltgrip doctor`: checks of a real hand, one line each, a hint for each failure.

Each part is a function returning `Check`s (check.py): the motors (motors.py), the camera
(camera.py), the calibration (calibration.py) and the bus (bus.py). They read; the only
writes are none: a doctor must not change the hand it examines.
"""
