"""Perception (paper V-B, Fig. 8): colour frame -> contour, centroid, hull, contacts, beta, theta.

Each step is a pure function in its own module so that tests, the offline evaluation and
the controller call them directly; `pipeline.Perception` chains them for one frame and
`nodes/perception.py` is the thin bus shell around it.
"""
