"""Calibration of one real hand: its fingers' zero and stroke, the camera-to-hand transform
and the objects' colour ranges, kept in one file per hand outside the repository
(`store.py`), made by `beltgrip calibrate` and read by the motor bridge, the controller,
capture and perception."""
