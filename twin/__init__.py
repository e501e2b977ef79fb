"""The digital twin of the AGV: pure, synchronous, deterministic, seeded.

``Twin`` runs the vehicle, its sensors and its navigation system by a fixed base step;
``TwinConfig`` holds every parameter, with the defaults of the design notes. The names below
are the twin's public face: the service and the experiments import from here only.
"""

from twin.config import BUDGET_NAMES, PROFILE_NAMES, ModeConfig, RatesConfig, TwinConfig
from twin.frames import wrap_angle
from twin.metrics import MeasuringInstrument, Metrics
from twin.nails import MAX_NAILS, NailMapConfig, NailSpec, check_nail_count
from twin.paths import MAX_COORDINATE_M, MAX_WAYPOINTS, Path, PathConfig
from twin.scenario import ConfigFileError, Scenario, load_scenario, scenario_from_tree
from twin.sensors import GyroDrift
from twin.snapshot import (
    FilterState,
    InjectedDrift,
    Layout,
    LineEvent,
    LineStatus,
    NailEvent,
    Pose,
    Snapshot,
    VehicleGeometry,
    WheelState,
)
from twin.twin import Twin, TwinDivergedError

__all__ = [
    "BUDGET_NAMES",
    "MAX_COORDINATE_M",
    "MAX_NAILS",
    "MAX_WAYPOINTS",
    "PROFILE_NAMES",
    "ConfigFileError",
    "FilterState",
    "GyroDrift",
    "InjectedDrift",
    "Layout",
    "LineEvent",
    "LineStatus",
    "MeasuringInstrument",
    "Metrics",
    "ModeConfig",
    "NailEvent",
    "NailMapConfig",
    "NailSpec",
    "Path",
    "PathConfig",
    "Pose",
    "RatesConfig",
    "Scenario",
    "Snapshot",
    "Twin",
    "TwinConfig",
    "TwinDivergedError",
    "VehicleGeometry",
    "WheelState",
    "check_nail_count",
    "load_scenario",
    "scenario_from_tree",
    "wrap_angle",
]
