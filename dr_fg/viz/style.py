"""One colour per method and per satellite class, shared by the rerun recording and the report figures."""

from __future__ import annotations

from collections.abc import Sequence

REFERENCE_RGB = (30, 30, 30)
REFERENCE_VIEWER_RGB = (235, 235, 235)
"""The reference on the viewer's dark background (the figures draw it dark on white)."""
BUILDING_RGB = (150, 150, 160)
RECEIVER_RGB = (230, 160, 40)  # the receiver positions of the line of sight

_METHOD_RGB = {
    "vo": (228, 26, 28),
    "vo+gps": (255, 127, 0),
    "imu+gps-tc": (77, 175, 74),
    "vo+gps-tc": (55, 126, 184),
    "joint": (152, 78, 163),
    "joint-batch": (166, 86, 40),
    "joint-novo": (247, 129, 191),
}
_EXTRA_RGB = ((0, 160, 160), (120, 120, 0), (0, 0, 128), (128, 0, 0))
"""For method names outside the known set, in their order of appearance."""

# Satellite classes in the sky plot.
SAT_LOS, SAT_NLOS, SAT_USED, SAT_EXCLUDED, SAT_UNUSED = range(5)
SAT_CLASS_NAMES = {
    SAT_LOS: "LOS (truth)",
    SAT_NLOS: "NLOS (truth)",
    SAT_USED: "used",
    SAT_EXCLUDED: "excluded",
    SAT_UNUSED: "not used",
}
SAT_CLASS_RGB = {
    SAT_LOS: (40, 180, 60),
    SAT_NLOS: (220, 40, 40),
    SAT_USED: (40, 180, 60),
    SAT_EXCLUDED: (220, 40, 40),
    SAT_UNUSED: (150, 150, 150),
}

CONVENTIONAL_RGB = (255, 127, 0)
"""The conventional per-epoch Doppler velocity (satellites used, heading available)."""
TC_RGB = (55, 126, 184)
"""The time-series tightly coupled heading."""
VISIBLE_RGB = (80, 80, 80)

INLIER_RGB = (40, 220, 60)
OUTLIER_RGB = (255, 50, 50)


def method_colors(methods: Sequence[str]) -> dict[str, tuple[int, int, int]]:
    """RGB (0-255) per method: the fixed colour of a known method, else the next spare colour."""
    spare = iter(_EXTRA_RGB * (1 + len(methods) // len(_EXTRA_RGB)))
    return {m: _METHOD_RGB[m] if m in _METHOD_RGB else next(spare) for m in methods}


def mpl_color(rgb: tuple[int, int, int]) -> tuple[float, float, float]:
    """An RGB triple 0-255 as matplotlib's 0-1 floats."""
    return tuple(c / 255.0 for c in rgb)
