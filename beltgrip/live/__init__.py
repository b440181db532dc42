"""The live view: our bus messages as Foxglove messages (camera, Fig. 8 overlay, signals,
the hand as a 2D scene), served over the Foxglove WebSocket protocol by nodes/foxglove.py
and written into MCAP by `beltgrip export --format foxglove`, from one set of pure
conversion functions so that a live session and a recording look alike.
"""
