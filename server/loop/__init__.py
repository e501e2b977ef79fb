"""The real-time loop: the one task that steps the twins and carries out every command.

The loop ticks on the wall clock (``tick_rate_hz``) and at each tick advances the twins by the
base steps the wall clock asks for, so that the simulated clock tracks the wall clock times
the speed factor without drift (:mod:`server.loop.clock`: the anchor, the catching up, the lag
and the slip). Commands from REST, the WebSocket and the viser panel reach it through one
queue, and only the loop task touches a twin (:mod:`server.loop.handling`). What it steps
goes out as frames (:mod:`server.loop.publisher`): to the hub and its WebSocket clients, to
the event log, and to observers such as the viser scene. :mod:`server.loop.runner` holds the
task itself: building the twins, ticking, faults, and the read-only views the handlers use.
"""

from server.loop.clock import SimClock
from server.loop.compare import COMPARE, PAPER_TABLE3_CM, caught_up
from server.loop.handling import FAULT_KINDS
from server.loop.publisher import ObservedFrame, Observer, Publisher, Tap, telemetry_frame
from server.loop.runner import (
    COMMANDS_PER_TICK,
    QUEUE_SIZE,
    NonFiniteStateError,
    SimLoop,
    TwinFactory,
    TwinSlot,
    default_twin_factory,
    non_finite,
)

__all__ = [
    "COMMANDS_PER_TICK",
    "COMPARE",
    "FAULT_KINDS",
    "PAPER_TABLE3_CM",
    "QUEUE_SIZE",
    "NonFiniteStateError",
    "ObservedFrame",
    "Observer",
    "Publisher",
    "SimClock",
    "SimLoop",
    "Tap",
    "TwinFactory",
    "TwinSlot",
    "caught_up",
    "default_twin_factory",
    "non_finite",
    "telemetry_frame",
]
