"""The scene's colours, and the sizes that make things readable at the framing distance.

One colour per thing shown, chosen apart in hue and lightness so that no two of them read as
the same on a white floor: the planned path near-black, the true trail green, the estimate
blue, the wheels' dead reckoning red, the inertial unit's heading orange, the compare twin
purple. The navigation's alarms are the loudest: a vehicle whose guide line is lost, or that
has stalled, turns red inside a red ring; a degraded line puts an amber ring round it. The legend
(:func:`server.scene.text.legend_markdown`) is written from these same constants.

Sizes are in metres on the floor. The default camera frames a path of span ``s`` from
``0.9 √2 s`` ≈ ``1.27 s`` away (:func:`server.scene.nodes.framing_camera`) with viser's 75°
vertical field of view; for the presets (``s`` ≈ 4 m) in a view 1000 pixels high, a pixel is
then about 8 mm on the floor, so a true trail's point of 3 cm is four pixels wide, a nail 13 pixels
across, and a heading arrow of 0.8 m some 100 pixels long.
"""

from collections.abc import Mapping
from typing import Final

Rgb = tuple[int, int, int]

PATH_RGB: Final[Rgb] = (25, 28, 38)
TRUE_RGB: Final[Rgb] = (40, 170, 60)
ESTIMATE_RGB: Final[Rgb] = (40, 100, 230)
INERTIAL_RGB: Final[Rgb] = (240, 130, 0)
DEAD_RECKONING_RGB: Final[Rgb] = (200, 40, 40)
COMPARE_RGB: Final[Rgb] = (150, 60, 200)
COMPARE_GHOST_RGB: Final[Rgb] = (205, 160, 235)

BODY_RGB: Final[Rgb] = (70, 110, 160)
WHEEL_RGB: Final[Rgb] = (40, 40, 40)
BAR_RGB: Final[Rgb] = (220, 40, 40)
GHOST_RGB: Final[Rgb] = (120, 190, 255)
NAIL_RGB: Final[Rgb] = (120, 120, 135)
#: The nails' grey as the batched node is given it: viser lights the instances of a batched
#: mesh much brighter than a single mesh of the same colour (their colours are taken as linear
#: values), so the grey that reads as NAIL_RGB on the floor is given darker.
NAIL_BATCH_RGB: Final[Rgb] = (40, 40, 52)
#: Colour of a flashing nail by the kind of reading.
FLASH_RGB: Final[Mapping[str, Rgb]] = {
    "read": (255, 205, 0),
    "ambiguous": (255, 205, 0),
    "clipped": (255, 120, 0),
    "unmatched": (200, 60, 220),
    "missed": (230, 30, 30),
}

#: The navigation's alarm (line lost, vehicle stalled): the vehicle's body and its ring.
ALARM_RGB: Final[Rgb] = (230, 20, 20)
#: A degraded line: the ring only.
WARN_RGB: Final[Rgb] = (245, 165, 0)

#: Width of a trail's points, metres: the true trail widest, so that the estimate's points on
#: top of it leave it showing at their sides.
TRUE_TRAIL_POINT_M: Final = 0.03
TRAIL_POINT_M: Final = 0.014
PATH_THICKNESS_M: Final = 0.008
NAIL_RADIUS_M: Final = 0.05
ARROW_LENGTH_M: Final = 0.8
ARROW_SHAFT_RADIUS_M: Final = 0.015
ARROW_HEAD_RADIUS_M: Final = 0.04
ARROW_HEAD_LENGTH_M: Final = 0.12
#: The alarm ring round a vehicle, radii on the floor, metres: clear of the body's corners
#: (0.26 m from the axle) and some ten pixels wide at the framing distance.
ALARM_RING_INNER_M: Final = 0.32
ALARM_RING_OUTER_M: Final = 0.42


def hex_colour(rgb: Rgb) -> str:
    """``#rrggbb``."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)
