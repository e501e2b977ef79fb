"""The twin in 3-D: a viser scene and control panel that follow the telemetry and steer the loop.

:class:`TwinScene` (:mod:`server.scene.twin_scene`) owns one :class:`viser.ViserServer` and
renders the service's own frames (:class:`server.schemas.TelemetryFrame`,
:class:`server.schemas.NailFrame`) of the main twin and, while one runs, of the compare twin,
and a run's :class:`twin.Layout` (the path, the surveyed nails, the vehicle's geometry); it
imports only the twin's public names and never touches a twin. :mod:`server.scene.nodes` holds
the 3-D nodes, :mod:`server.scene.panel` the control panel and its callbacks,
:mod:`server.scene.text` the legend, the markdown and the labels, :mod:`server.scene.palette`
the colours and sizes.

Scene nodes (the names a browser test can look for):

================================  ===============================================================
``/floor``                        infinite grid, 1 m sections and 0.25 m cells
``/path``                         the planned path, line segments (closed paths include the last
                                  leg), drawn above the trails
``/nails``                        every nail of the map, one batched mesh (a disc per nail,
                                  instance ``i`` at nail ``i`` = ``nail_id``); absent for a
                                  map without nails
``/nail_flashes/{k}``             ``k`` < ``FLASH_SLOTS``: discs that light the nails just read,
                                  coloured by the reading's kind, for a moment
``/nail_label``                   Δd and correction of the latest reading, at its nail (or where
                                  the estimate put a reading that no map nail matches), for a
                                  while
``/agv``                          frame at the TRUE pose, origin at the middle of the drive axle
``/agv/body``                     body box, 0.36 × 0.26 × 0.08 m, ending where the sensor bar
                                  begins
``/agv/wheel_left``               drive wheel of the layout's radius, at +track/2
``/agv/wheel_right``              drive wheel at −track/2
``/agv/sensor_bar``               the magnetic sensor bar, the layout's bar offset ahead of the
                                  axle
``/agv/alarm``                    a ring on the floor round the vehicle, shown with the
                                  navigation's alarms: red when the guide line is lost or the
                                  vehicle stalled (the body turns red too), amber when the line
                                  is degraded
``/ghost``                        frame at the ESTIMATED pose; same children as ``/agv``,
``/ghost/body`` …                 translucent: ``/ghost/body``, ``/ghost/wheel_left``,
                                  ``/ghost/wheel_right``, ``/ghost/sensor_bar``
``/headings/true``                arrow at the true position along the true heading
``/headings/filtered``            … along the Kalman-filtered heading
``/headings/inertial``            … along the inertial unit's (gyro-integrated) heading
``/trails/true``                  the last ``trail_points`` true positions (point cloud)
``/trails/estimate``              the last ``trail_points`` estimated positions
``/trails/dead_reckoning``        the last ``trail_points`` positions of wheel odometry alone
``/compare``                      the compare twin's nodes, visible while its frames come:
``/compare/agv/…``                its vehicle at its true pose (the same parts as ``/agv``,
                                  its alarm ring too),
``/compare/ghost/…``              its ghost at its estimate,
``/compare/trails/true``          its true trail,
``/compare/trails/estimate``      its estimate's trail
================================  ===============================================================

The vehicle nodes exist once a layout has been drawn (:meth:`TwinScene.set_path`).
"""

from server.scene.nodes import (
    COMPARE_ROOT,
    FLASH_S,
    FLASH_SCALE,
    FLASH_SLOTS,
    LABEL_S,
    TRAIL_SPACING_M,
    Framing,
    framing_camera,
    path_segments,
    yaw_to_wxyz,
)
from server.scene.palette import ALARM_RGB, FLASH_RGB, NAIL_RGB, WARN_RGB, hex_colour
from server.scene.panel import COMMANDS, HOLD_S, Control, OnCommand
from server.scene.text import alarm_level, legend_markdown, line_markdown
from server.scene.twin_scene import (
    COMPARE_TIMEOUT_S,
    RATE_HZ,
    SLOW_PERIOD_S,
    SceneStartError,
    TwinScene,
)

__all__ = [
    "ALARM_RGB",
    "COMMANDS",
    "COMPARE_ROOT",
    "COMPARE_TIMEOUT_S",
    "FLASH_RGB",
    "FLASH_S",
    "FLASH_SCALE",
    "FLASH_SLOTS",
    "HOLD_S",
    "LABEL_S",
    "NAIL_RGB",
    "RATE_HZ",
    "SLOW_PERIOD_S",
    "TRAIL_SPACING_M",
    "WARN_RGB",
    "Control",
    "Framing",
    "OnCommand",
    "SceneStartError",
    "TwinScene",
    "alarm_level",
    "framing_camera",
    "hex_colour",
    "legend_markdown",
    "line_markdown",
    "path_segments",
    "yaw_to_wxyz",
]
