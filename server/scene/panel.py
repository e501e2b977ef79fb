"""The scene's control panel: its widgets, their callbacks, and how they follow the frames.

Folders *Status*, *Legend*, *View*, *Mode*, *Path*, *Gyro drift*, *Run*, *Plots*, *Metrics*:
what each colour stands for, *Follow the vehicle* and *Frame the path* for the camera, mode
dropdown and the three improvement switches, path preset, gyro drift bias and ramp with *Apply
drift* / *Clear drift*, *Pause* / *Resume* / *Reset*, the speed factor slider (0.1–20), uPlot
charts of the heading error (filtered and inertial unit, degrees) and of the cross-track error
(mm), and the running metrics (with a column for the compare twin while one runs).

The view controls move only the camera of the browser that uses them; they steer nothing, so
they stay enabled when the panel is read-only.

Commands. A GUI callback runs in viser's thread pool and must not touch the twin: it only
calls ``on_command(name, args)``, which the service turns into an entry of its command queue.
The names and arguments are listed in :data:`COMMANDS`.

Feedback loops. The panel follows the frames: when the mode or the speed changes elsewhere
(REST, WebSocket, another browser), the widgets are set from the frame. viser runs
``on_update`` callbacks synchronously, with ``event.client is None``, when the server assigns
a value; those events are not the user's and send no command. A control the user has just
changed ignores the frames for :data:`HOLD_S` so that the frames still in flight, from before
the loop took the command, do not flip it back. The drift fields are the user's draft: they
follow the frames only when the reported drift changes.
"""

import logging
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Final, Literal, TypeVar

import numpy as np
import numpy.typing as npt
import viser
import viser.uplot

from server.scene.text import legend_markdown, metrics_markdown, status_markdown
from server.schemas import TelemetryFrame
from twin import wrap_angle

logger = logging.getLogger(__name__)

#: What a GUI callback hands to ``on_command``: name → the argument keys it carries.
#: ``set_mode`` carries either ``mode`` or the three switches.
COMMANDS: Final[Mapping[str, tuple[str, ...]]] = {
    "set_mode": ("mode", "heading_filter", "fuzzy_pid", "nail_correction"),
    "set_path": ("preset",),
    "set_gyro_drift": ("bias_dps", "ramp_dps_per_s"),
    "clear_gyro_drift": (),
    "pause": (),
    "resume": (),
    "reset": (),
    "set_speed": ("speed",),
}

OnCommand = Callable[[str, dict[str, Any]], None]
#: Called with the client whose user asked to frame the path.
OnFramePath = Callable[[viser.ClientHandle], object]

MODE_PRESETS: Final = ("improved", "conventional")
#: ``custom`` shows an ablation reported by the frames; choosing it sends nothing.
MODE_OPTIONS: Final = (*MODE_PRESETS, "custom")
SWITCHES: Final = ("heading_filter", "fuzzy_pid", "nail_correction")
PATH_PRESETS: Final = ("trapezoid", "curve")
#: ``custom`` shows a path given as waypoints; choosing it sends nothing.
PATH_OPTIONS: Final = (*PATH_PRESETS, "custom")
SPEED_MIN: Final = 0.1
SPEED_MAX: Final = 20.0
#: Samples kept in each chart (20 s at 30 Hz).
PLOT_POINTS: Final = 600
#: How long a control the user just changed ignores the frames, seconds.
HOLD_S: Final = 1.0

FloatArray = npt.NDArray[np.float64]
T = TypeVar("T")


def _assign(handle: viser.GuiInputHandle[T], value: T) -> None:
    """Set a GUI input's value.

    viser declares the ``value`` setter apart from its getter, which mypy reads as a read-only
    property; the setter exists and is what viser's examples use.
    """
    handle.value = value  # type: ignore[misc]


Control = (
    viser.GuiDropdownHandle[str]
    | viser.GuiCheckboxHandle
    | viser.GuiNumberHandle[float]
    | viser.GuiSliderHandle[float]
    | viser.GuiButtonHandle
)


@dataclass(frozen=True, slots=True)
class _Widgets:
    """The control panel's handles."""

    replay: viser.GuiMarkdownHandle
    status: viser.GuiMarkdownHandle
    mode: viser.GuiDropdownHandle[str]
    switches: Mapping[str, viser.GuiCheckboxHandle]
    path_preset: viser.GuiDropdownHandle[str]
    drift_bias: viser.GuiNumberHandle[float]
    drift_ramp: viser.GuiNumberHandle[float]
    speed: viser.GuiSliderHandle[float]
    buttons: Mapping[str, viser.GuiButtonHandle]
    heading_plot: viser.GuiUplotHandle
    cross_track_plot: viser.GuiUplotHandle
    metrics: viser.GuiMarkdownHandle
    legend: viser.GuiMarkdownHandle
    follow: viser.GuiCheckboxHandle
    frame_path: viser.GuiButtonHandle

    def controls(self) -> dict[str, Control]:
        inputs: dict[str, Control] = {"mode": self.mode, **self.switches}
        inputs |= {
            "path_preset": self.path_preset,
            "drift_bias": self.drift_bias,
            "drift_ramp": self.drift_ramp,
            "speed": self.speed,
        }
        return inputs | dict(self.buttons)


class Panel:
    """The control panel of one scene.

    Args:
        on_command: Called as ``on_command(name, args)`` from viser's thread pool when the
            user acts (see :data:`COMMANDS`).
        read_only: Disable every control (and ignore any update a client sends anyway).
        clock: Monotonic seconds, for the control holds.
    """

    def __init__(
        self,
        on_command: OnCommand,
        *,
        read_only: bool,
        clock: Callable[[], float],
        on_frame_path: OnFramePath | None = None,
        may_steer: Callable[[int | None], bool] | None = None,
    ):
        self._on_command = on_command
        self._on_frame_path = on_frame_path
        self.read_only = read_only
        #: Whether a client may steer (the scene's gate, :mod:`server.scene_access`); None: all.
        self._may_steer = may_steer
        self._clock = clock
        self._widgets: _Widgets | None = None
        self._plot_rows: deque[tuple[float, float, float, float]] = deque(maxlen=PLOT_POINTS)
        self._plots_dirty = False
        self._hold_until: dict[str, float] = {}
        self._last_drift: tuple[float, float] | None = None

    def _require(self) -> _Widgets:
        if self._widgets is None:
            raise RuntimeError("the scene is not started: call start() first")
        return self._widgets

    @property
    def controls(self) -> dict[str, Control]:
        return self._require().controls()

    @property
    def view_controls(self) -> dict[str, Control]:
        """The camera's controls: ``follow`` (a checkbox) and ``frame_path`` (a button)."""
        widgets = self._require()
        return {"follow": widgets.follow, "frame_path": widgets.frame_path}

    @property
    def camera_follows(self) -> bool:
        """Whether the cameras follow the vehicle."""
        return self._widgets is not None and bool(self._widgets.follow.value)

    def stop_camera_follow(self) -> None:
        if self._widgets is not None:
            _assign(self._widgets.follow, False)

    def forget(self) -> None:
        """Drop the widgets (of a server that stopped) and what the panel remembered."""
        self._widgets = None
        self._hold_until.clear()
        self._plot_rows.clear()
        self._last_drift = None

    # ---------------------------------------------------------------------------- building

    def build(self, gui: viser.GuiApi) -> None:
        ro = self.read_only
        with gui.add_folder("Status"):
            # Shown while the scene replays a recording instead of the live twin.
            replay = gui.add_markdown("", visible=False)
            status = gui.add_markdown("waiting for the twin…")
        with gui.add_folder("Legend"):
            legend = gui.add_markdown(legend_markdown())
        with gui.add_folder("View"):
            follow = gui.add_checkbox("Follow the vehicle", False)
            frame_path = gui.add_button("Frame the path")
            frame_path.on_click(self._on_frame_path_click)
        with gui.add_folder("Mode"):
            mode: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Mode", MODE_OPTIONS, initial_value="improved", disabled=ro
            )
            mode.on_update(self._on_mode)
            switches = {
                key: gui.add_checkbox(label, True, disabled=ro)
                for key, label in zip(
                    SWITCHES, ("Heading filter", "Fuzzy PID", "Nail correction"), strict=True
                )
            }
            for switch in switches.values():
                switch.on_update(self._on_switch)
        with gui.add_folder("Path"):
            path_preset: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Preset", PATH_OPTIONS, initial_value=PATH_PRESETS[0], disabled=ro
            )
            path_preset.on_update(self._on_path)
        buttons: dict[str, viser.GuiButtonHandle] = {}
        with gui.add_folder("Gyro drift"):
            drift_bias = gui.add_number("Bias (°/s)", 0.0, step=0.01, disabled=ro)
            drift_ramp = gui.add_number("Ramp (°/s²)", 0.0, step=0.001, disabled=ro)
            buttons["drift_apply"] = gui.add_button("Apply drift", disabled=ro)
            buttons["drift_apply"].on_click(self._on_drift_apply)
            buttons["drift_clear"] = gui.add_button("Clear drift", disabled=ro)
            buttons["drift_clear"].on_click(self._on_drift_clear)
        with gui.add_folder("Run"):
            for key, label in (("pause", "Pause"), ("resume", "Resume"), ("reset", "Reset")):
                buttons[key] = gui.add_button(label, disabled=ro)
                buttons[key].on_click(self._button_handler(key))
            speed = gui.add_slider(
                "Speed ×", min=SPEED_MIN, max=SPEED_MAX, step=0.1, initial_value=1.0, disabled=ro
            )
            speed.on_update(self._on_speed)
        empty = np.zeros(0, dtype=np.float64)
        with gui.add_folder("Plots"):
            heading_plot = gui.add_uplot(
                (empty, empty, empty),
                (
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="filtered (°)", stroke="#3c78e6", width=1.5),
                    viser.uplot.Series(label="inertial (°)", stroke="#f08c14", width=1.5),
                ),
                title="Heading error",
                scales={"x": viser.uplot.Scale(time=False, auto=True)},
                legend=viser.uplot.Legend(show=True),
                aspect=1.6,
            )
            cross_track_plot = gui.add_uplot(
                (empty, empty),
                (
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="cross-track (mm)", stroke="#28aa3c", width=1.5),
                ),
                title="Cross-track error",
                scales={"x": viser.uplot.Scale(time=False, auto=True)},
                legend=viser.uplot.Legend(show=True),
                aspect=1.6,
            )
        with gui.add_folder("Metrics"):
            metrics = gui.add_markdown("no metrics yet")
        self._widgets = _Widgets(
            replay=replay,
            status=status,
            mode=mode,
            switches=switches,
            path_preset=path_preset,
            drift_bias=drift_bias,
            drift_ramp=drift_ramp,
            speed=speed,
            buttons=buttons,
            heading_plot=heading_plot,
            cross_track_plot=cross_track_plot,
            metrics=metrics,
            legend=legend,
            follow=follow,
            frame_path=frame_path,
        )

    # ---------------------------------------------------------------------- following frames

    def show_path_preset(self, preset: str | None) -> None:
        shown = preset if preset is not None and preset in PATH_PRESETS else "custom"
        _assign(self._require().path_preset, shown)

    def clear_charts(self) -> None:
        self._plot_rows.clear()
        self._plots_dirty = True

    def add_to_charts(self, frame: TelemetryFrame) -> None:
        headings = frame.headings
        self._plot_rows.append(
            (
                frame.t_s,
                math.degrees(wrap_angle(headings.filtered_rad - headings.true_rad)),
                math.degrees(wrap_angle(headings.inertial_rad - headings.true_rad)),
                frame.guidance.cross_track_m * 1000.0,
            )
        )
        self._plots_dirty = True

    def push_slow(
        self, frame: TelemetryFrame | None, compare: TelemetryFrame | None = None
    ) -> None:
        """The heavy messages: the charts (if they changed) and the two markdown panes."""
        widgets = self._require()
        if self._plots_dirty:
            rows = np.asarray(self._plot_rows, dtype=np.float64).reshape(-1, 4)
            widgets.heading_plot.data = (rows[:, 0], rows[:, 1], rows[:, 2])
            widgets.cross_track_plot.data = (rows[:, 0], rows[:, 3])
            self._plots_dirty = False
        if frame is not None:
            widgets.status.content = status_markdown(frame, compare)
            widgets.metrics.content = metrics_markdown(frame, compare)

    def show_replay(self, label: str | None) -> None:
        """Say that the scene replays a recording (``label``), or that it is live (None)."""
        widgets = self._require()
        if label is None:
            widgets.replay.visible = False
            widgets.replay.content = ""
            return
        widgets.replay.content = label
        widgets.replay.visible = True

    def _held(self, group: str, now: float) -> bool:
        return now < self._hold_until.get(group, -math.inf)

    def follow(self, frame: TelemetryFrame, now: float) -> None:
        """Set the mode, speed and drift widgets from a frame (those not held by the user)."""
        # Assigning a value runs its on_update callbacks with event.client None, which the
        # handlers ignore; an unchanged value is not even sent.
        widgets = self._require()
        mode = frame.mode
        if not self._held("mode", now):
            _assign(widgets.mode, mode.name if mode.name in MODE_OPTIONS else "custom")
            for key, switch in widgets.switches.items():
                _assign(switch, bool(getattr(mode, key)))
        if math.isfinite(frame.speed) and not self._held("speed", now):
            _assign(widgets.speed, min(max(frame.speed, SPEED_MIN), SPEED_MAX))
        drift = frame.faults.gyro_drift
        reported = (drift.bias_dps, drift.ramp_dps_per_s)
        if reported != self._last_drift:
            # The fields are the user's draft: overwritten only when the drift changes.
            self._last_drift = reported
            _assign(widgets.drift_bias, drift.bias_dps)
            _assign(widgets.drift_ramp, drift.ramp_dps_per_s)

    def chart_data(self, name: Literal["heading", "cross_track"]) -> tuple[FloatArray, ...]:
        widgets = self._require()
        plot = widgets.heading_plot if name == "heading" else widgets.cross_track_plot
        return tuple(plot.data)

    def markdown(self, name: Literal["status", "metrics", "legend", "replay"]) -> str:
        widgets = self._require()
        handles = {
            "status": widgets.status,
            "metrics": widgets.metrics,
            "legend": widgets.legend,
            "replay": widgets.replay,
        }
        return handles[name].content

    # ------------------------------------------------------------------------ GUI callbacks
    # viser's thread pool. They read the panel and hand a command over, nothing else.

    def _emit(
        self,
        event: viser.GuiEvent[Any],
        name: str,
        args: dict[str, Any],
        *,
        hold: str | None = None,
    ) -> None:
        if event.client is None or self.read_only:
            # The server's own assignment (the panel following a frame), or a client poking at
            # disabled controls.
            return
        if self._may_steer is not None and not self._may_steer(event.client_id):
            # A client of a foreign page, or one that has not proved the token: it watches.
            return
        if hold is not None:
            self._hold_until[hold] = self._clock() + HOLD_S
        try:
            self._on_command(name, args)
        except Exception:
            logger.exception("the %s command from the viser panel was not handed over", name)

    def _on_mode(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        value = event.target.value
        if value in MODE_PRESETS:
            self._emit(event, "set_mode", {"mode": value}, hold="mode")

    def _on_switch(self, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        # All three, read together: two quick clicks must not undo each other.
        widgets = self._require()
        switches = {key: bool(switch.value) for key, switch in widgets.switches.items()}
        self._emit(event, "set_mode", switches, hold="mode")

    def _on_path(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        value = event.target.value
        if value in PATH_PRESETS:
            self._emit(event, "set_path", {"preset": value})

    def _on_speed(self, event: viser.GuiEvent[viser.GuiSliderHandle[float]]) -> None:
        self._emit(event, "set_speed", {"speed": float(event.target.value)}, hold="speed")

    def _on_drift_apply(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        widgets = self._require()
        args = {
            "bias_dps": float(widgets.drift_bias.value),
            "ramp_dps_per_s": float(widgets.drift_ramp.value),
        }
        self._emit(event, "set_gyro_drift", args)

    def _on_frame_path_click(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        # Only the camera of the browser that clicked: nothing is steered, read-only or not.
        if event.client is None or self._on_frame_path is None:
            return
        try:
            self._on_frame_path(event.client)
        except Exception:
            logger.exception("framing the path for a viser client failed")

    def _on_drift_clear(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        self._emit(event, "clear_gyro_drift", {})

    def _button_handler(self, name: str) -> Callable[[viser.GuiEvent[viser.GuiButtonHandle]], None]:
        def handler(event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            self._emit(event, name, {})

        return handler
