"""The paper's published results (Tables 5 and 6), kept beside ours in the reports.

Transcribed from the paper's text; Table 6 gives the average angle (deg) and its standard
deviation per sample and method, bold where the goal was reached.
"""

from __future__ import annotations

METHODS = ("proposed", "A", "B")

# Table 5: rates in % per case, size and method.
TABLE5: dict[str, dict[str, dict[str, float]]] = {
    "success": {
        "large": {"proposed": 68.8, "A": 50.0, "B": 50.0},
        "small": {"proposed": 75.0, "A": 60.0, "B": 55.6},
        "total": {"proposed": 71.9, "A": 55.0, "B": 52.8},
    },
    "stall": {  # "Failure to rotate"
        "large": {"proposed": 5.6, "A": 10.0, "B": 0.0},
        "small": {"proposed": 25.0, "A": 21.3, "B": 18.8},
        "total": {"proposed": 15.3, "A": 15.6, "B": 9.4},
    },
    "drop": {
        "large": {"proposed": 25.6, "A": 40.0, "B": 50.0},
        "small": {"proposed": 0.0, "A": 18.8, "B": 25.6},
        "total": {"proposed": 12.8, "A": 29.4, "B": 37.8},
    },
}

# Table 6: (average, std. dev.) of the rotation angle in deg, per shape, size, method.
_T6 = """
triangle large 359.29 0.48 359.07 0.06 360.77 0.67
triangle small 359.81 0.83 359.57 0.80 359.75 0.79
right_triangle large 52.61 2.79 49.83 7.88 51.08 4.62
right_triangle small 110.63 5.61 105.85 7.26 101.67 5.06
square large 359.21 0.35 359.48 0.43 359.48 0.75
square small 359.17 0.12 359.15 0.10 359.13 0.11
rectangle large 359.25 0.18 91.51 0.48 78.06 1.37
rectangle small 359.16 0.16 90.40 1.24 90.16 1.44
long_rectangle large 64.46 1.64 63.83 1.23 63.03 1.86
long_rectangle small 88.40 1.15 59.49 1.51 58.13 0.84
trapezoid large 359.16 0.19 84.17 6.02 77.03 1.31
trapezoid small 359.31 0.16 88.76 1.63 87.52 2.83
asymmetric_trapezoid large 71.78 1.51 76.00 1.36 74.21 1.51
asymmetric_trapezoid small 360.68 0.28 293.78 110.77 77.32 2.16
l_angle large 360.66 0.71 359.43 0.30 357.38 3.02
l_angle small 359.96 1.18 359.73 0.89 359.55 0.79
medium_l_angle large 360.11 0.74 95.37 54.63 76.63 1.54
medium_l_angle small 360.32 0.64 348.66 33.96 341.15 56.57
low_l_angle large 102.45 10.74 70.30 1.48 69.00 2.72
low_l_angle small 104.41 4.72 77.41 16.66 70.77 12.54
star large 360.65 0.83 359.29 0.24 359.42 0.89
star small 360.28 0.64 359.27 1.13 359.40 0.22
hexagon large 359.12 0.08 359.57 0.35 359.08 0.06
hexagon small 360.71 1.19 360.21 0.90 360.9 1.04
circle large 360.81 0.17 359.86 0.75 359.74 0.87
circle small 361.11 0.85 360.63 0.99 361.18 0.13
ellipse large 360.59 1.09 359.34 0.26 359.30 0.60
ellipse small 359.80 1.02 359.51 0.26 359.88 0.87
long_ellipse large 63.19 1.94 53.86 1.52 51.21 1.69
long_ellipse small 92.49 2.92 49.34 2.94 47.83 2.54
pear large 359.85 1.13 359.16 1.57 359.11 0.06
pear small 359.51 0.81 359.99 0.95 360.86 0.81
"""


def _parse_t6() -> dict[tuple[str, str], dict[str, tuple[float, float]]]:
    out = {}
    for line in _T6.strip().splitlines():
        name, size, *v = line.split()
        f = [float(x) for x in v]
        out[(name, size)] = {m: (f[2 * i], f[2 * i + 1]) for i, m in enumerate(METHODS)}
    return out


TABLE6 = _parse_t6()
TABLE6_TOTAL = {
    "large": {"proposed": (269.57, 1.54), "A": (216.25, 4.91), "B": (213.41, 1.47)},
    "small": {"proposed": (294.73, 1.39), "A": (249.48, 11.38), "B": (234.65, 5.55)},
}
