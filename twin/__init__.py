"""The digital twin of the AGV: pure, synchronous, deterministic, seeded.

``Twin`` runs the vehicle, its sensors and its navigation system by a fixed base step;
``TwinConfig`` holds every parameter, with the defaults of the design notes.
"""

from twin.config import ModeConfig, RatesConfig, TwinConfig
from twin.nails import NailMapConfig, NailSpec
from twin.paths import PathConfig
from twin.sensors import GyroDrift
from twin.snapshot import FilterState, NailEvent, Pose, Snapshot, WheelState
from twin.twin import Twin, TwinDivergedError

__all__ = [
    "FilterState",
    "GyroDrift",
    "ModeConfig",
    "NailEvent",
    "NailMapConfig",
    "NailSpec",
    "PathConfig",
    "Pose",
    "RatesConfig",
    "Snapshot",
    "Twin",
    "TwinConfig",
    "TwinDivergedError",
    "WheelState",
]
