"""The controller: the paper's eqs. (1)-(14) as pure functions and a per-frame Controller.

`equations` holds one named function per equation, `geometry` the contact-point analysis of
the convex hull (paper V-B), `controller` the stateful step that turns an
`ObjectObservation` and a `HandState` into a `HandCommand` and a `ControllerState`.
"""
