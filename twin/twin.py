"""The twin: the AGV, its sensors and its navigation system, stepped by a fixed base dt.

One base step (1 ms by default) runs, in pipeline order:

1. the drive: each wheel's speed loop (plain or fuzzy-tuned incremental PID, eq. 10) on its
   encoder's windowed speed, its DC motor through the gearbox and its encoder
   (:mod:`twin.drive`); the true motion of the vehicle from the wheels' true rotations (slip,
   unequal wheels, track error, :mod:`twin.vehicle`);

every ``navigation_every`` steps (100 Hz):

2. the gyro sample and the inertial unit's angle; the encoders' odometry (eq. 1) and the dead
   reckoning on it alone (eqs. 13–15, :mod:`twin.odometry`);
3. the heading filter (eqs. 2–9, :mod:`twin.heading_filter`) and the navigation estimate
   (eqs. 13–14 with the heading in use, :mod:`twin.navigation`);
4. the growth of the estimate's covariance (:mod:`twin.fix_filter`, in every mode) and, with
   the nail correction on, the bar's reading and the weighted, gated fix at the nails
   (section 3, eqs. 11–12 and the twin's additions, :mod:`twin.nail_navigation`);

and every ``guidance_every`` steps (50 Hz):

5. the miss watch and the guide line's state (:mod:`twin.line_watch`), and what is done about a
   lost line (stop with the alarm, sweep for it, or drive on);
6. the path follower on the *estimated* pose, giving the two wheel-speed setpoints
   (:mod:`twin.guidance`), and a sample of the running metrics against the truth
   (:mod:`twin.metrics`).

Switching the nail correction on while running opens a fresh fix window from the estimate as it
is, with its covariance grown since the last fix: the first nail within the bar's reach is
weighed against that, and taken.

The heading in use is the inertial unit's angle in conventional mode, the filter's heading with
the heading filter on. The filter runs in every mode, so its heading can be watched beside the
other two, and a mode change while running switches the source without a jump in its state.
Randomness comes only from generators spawned from the seed at :meth:`Twin.reset`, one per noise
source, and no source draws a different number of samples in one mode than in another.
"""

import math

from twin.config import ModeConfig, TwinConfig
from twin.drive import DriveTrain, WheelDrive
from twin.frames import wrap_angle
from twin.guidance import PathFollower
from twin.heading_filter import HeadingFilter
from twin.line_watch import STANDSTILL
from twin.magnets import SensorBar, calibrate
from twin.metrics import PathTracking
from twin.nail_navigation import NailNavigation
from twin.nails import NailMap
from twin.navigation import NavigationEstimate
from twin.noise import NormalStream, spawn_generators
from twin.odometry import WheelOdometry
from twin.paths import Path, PathConfig
from twin.sensors import Gyro, GyroDrift
from twin.snapshot import Layout, Pose, Snapshot, VehicleGeometry
from twin.vehicle import VehicleTruth


class TwinDivergedError(RuntimeError):
    """The simulation produced a non-finite number: the configuration makes it diverge."""


class Twin:
    """The digital twin of the AGV. Pure, synchronous, deterministic for a given seed."""

    def __init__(self, config: TwinConfig | None = None, seed: int = 0) -> None:
        self.config = config if config is not None else TwinConfig()
        self.seed = seed
        self.reset()

    # ----------------------------------------------------------------------------- commands

    def reset(self, seed: int | None = None, config: TwinConfig | None = None) -> Snapshot:
        """Start the run again from the path's start, optionally with a new seed or config."""
        if seed is not None:
            self.seed = int(seed)
        if config is not None:
            self.config = config
        cfg = self.config
        gens = spawn_generators(self.seed)
        rates = cfg.rates
        self._dt = rates.base_dt_s
        self._nav_every = rates.navigation_every
        self._guide_every = rates.guidance_every
        self._nav_dt = rates.navigation_dt_s
        self._guide_dt = rates.guidance_dt_s
        self._k = 0

        self.path = Path(cfg.path)
        x0, y0 = self.path.point_at(0.0)
        yaw0 = self.path.heading_at(0.0)
        vehicle = cfg.vehicle
        self._r_nominal = vehicle.wheel_radius_m
        slip_left, slip_right = NormalStream(gens["slip_left"]), NormalStream(gens["slip_right"])
        self._truth = VehicleTruth(
            vehicle, slip_left, slip_right, x0, y0, yaw0, gens["wheel_tolerances"]
        )
        self._yaw_at_nav = yaw0
        load = vehicle.wheel_load_inertia_kgm2
        self._left = WheelDrive(cfg.motor, load, cfg.encoder, cfg.speed_control, self._dt)
        self._right = WheelDrive(cfg.motor, load, cfg.encoder, cfg.speed_control, self._dt)
        self._drive = DriveTrain(self._left, self._right, self._truth)

        white, walk = NormalStream(gens["gyro_white"]), NormalStream(gens["gyro_bias"])
        self._gyro = Gyro(cfg.gyro, 1.0 / self._nav_dt, white, walk, gens["gyro_constants"])
        m_per_count = 2.0 * math.pi * self._r_nominal / cfg.encoder.counts_per_wheel_rev
        self._odometry = WheelOdometry(m_per_count, vehicle.track_width_m, x0, y0, yaw0)
        self._filter = HeadingFilter(cfg.heading_filter, self._nav_dt, yaw0)
        self._estimate = NavigationEstimate(self._filter, self._gyro, self._nav_dt, x0, y0, yaw0)

        self.nail_map = NailMap(
            cfg.nails,
            self.path,
            gens["nail_placement"],
            gens["nail_strength"],
            gens["floor_height"],
        )
        bar = SensorBar(cfg.magnets, gens["magnet_offsets"], NormalStream(gens["bar_drive_noise"]))
        read_noise = NormalStream(gens["magnet_read"])
        self.calibration = calibrate(bar, cfg.magnets, gens["magnet_calibration"])
        self._nails = NailNavigation(
            cfg.nails,
            cfg.nail_navigation,
            cfg.magnets,
            self.nail_map,
            bar,
            read_noise,
            self.calibration,
            enabled=cfg.mode.nail_correction,
        )
        self._gyro_angle_at_nav = 0.0
        self._nail_stations: list[float] | None = None
        self._sweeping = False
        self._sweeps = 0

        self._follower = PathFollower(cfg.guidance, self.path, vehicle.track_width_m)
        self._tracking = PathTracking(self.path, x0, y0)
        self._mode = cfg.mode
        self._route(cfg.mode)
        self._guide()
        return self.snapshot()

    def set_mode(self, mode: ModeConfig) -> None:
        """Switch improvements on or off while running. The nail correction switched off drops
        what it learnt; switched on, it opens a fresh fix window from the estimate as it is."""
        self.config = self.config.model_copy(update={"mode": mode})
        was_on = self._mode.nail_correction
        self._mode = mode
        self._route(mode)
        if was_on and not mode.nail_correction:
            self._nails.forget(self.time_s, self._estimate)
        elif mode.nail_correction and not was_on:
            self._nails.open_window(self.time_s, self._estimate, "nail correction switched on")

    def set_path(self, path: PathConfig) -> Snapshot:
        """Restart the run, same seed, on another path."""
        return self.reset(config=self.config.model_copy(update={"path": path}))

    def set_gyro_drift(self, drift: GyroDrift) -> None:
        """Inject a gyro drift from now on (a zero drift clears it)."""
        self._gyro.set_drift(drift, self.time_s)

    def layout(self) -> Layout:
        """The path, the surveyed nails and the vehicle's geometry of this run."""
        cfg = self.config
        path = self.path.to_dict()
        return Layout(
            preset=cfg.path.preset,
            closed=bool(path["closed"]),
            length_m=float(path["length_m"]),
            waypoints=tuple((float(x), float(y)) for x, y in path["waypoints"]),
            vertex_s_m=tuple(float(s) for s in path["vertex_s_m"]),
            nails=tuple((float(x), float(y)) for x, y in self.nail_map.surveyed.tolist()),
            vehicle=VehicleGeometry(
                track_width_m=cfg.vehicle.track_width_m,
                wheel_radius_m=cfg.vehicle.wheel_radius_m,
                bar_forward_offset_m=cfg.magnets.bar_forward_offset_m,
                sensor_spacing_m=cfg.magnets.sensor_spacing_m,
            ),
        )

    @property
    def time_s(self) -> float:
        """Simulated time since the reset."""
        return self._k * self._dt

    @property
    def finished(self) -> bool:
        """The vehicle has reached the end of an open path."""
        return self._follower.finished

    def _route(self, mode: ModeConfig) -> None:
        """Route the wheel loops and the heading in use by the mode."""
        self._mode_name = mode.name
        self._left.use_fuzzy(mode.fuzzy_pid)
        self._right.use_fuzzy(mode.fuzzy_pid)
        self._estimate.filter_in_use = mode.heading_filter

    # -------------------------------------------------------------------------------- stepping

    def step(self) -> Snapshot:
        """Advance one base dt; the snapshot after it."""
        self._run(1)
        return self.snapshot()

    def advance(self, steps: int) -> Snapshot:
        """Advance ``steps`` base steps; the snapshot after the last (events of all of them)."""
        self._run(steps)
        return self.snapshot()

    def run_for(self, seconds: float) -> Snapshot:
        """Advance by a simulated duration (rounded to whole base steps)."""
        return self.advance(round(seconds / self._dt))

    def _run(self, steps: int) -> None:
        """Base steps: the drive (1) every step, then navigation (2–4) and guidance (5) when
        due; the drive's steps up to the next navigation step are taken in one call."""
        k = self._k
        end = k + steps
        nav_every = self._nav_every
        guide_every = self._guide_every
        run_drive = self._drive.run
        navigate = self._navigate
        guide = self._guide
        while k < end:
            count = nav_every - k % nav_every
            if end - k < count:
                count = end - k
            run_drive(count)
            k += count
            self._k = k
            if k % nav_every == 0:
                navigate()
                if k % guide_every == 0:
                    guide()

    def _navigate(self) -> None:
        """Gyro and odometry (2), heading filter and estimate (3), covariance and nail
        correction (4)."""
        nav_dt = self._nav_dt
        truth = self._truth
        gyro = self._gyro
        yaw = truth.yaw
        gyro_rate = gyro.sample((yaw - self._yaw_at_nav) / nav_dt, self._k * self._dt)
        self._yaw_at_nav = yaw
        odometry = self._odometry
        ds, dyaw = odometry.update(*self._drive.counts())
        nails = self._nails
        drift_rate = nails.drift_rate(gyro_rate)
        estimate = self._estimate
        heading_filter = self._filter
        heading_filter.predict(dyaw / nav_dt, drift_rate)
        angle = gyro.angle_rad
        heading_filter.update_gyro(estimate.inertial_yaw_rad)
        yaw_before = estimate.yaw
        estimate.advance(ds, drift_rate)
        gyro_turn = angle - self._gyro_angle_at_nav
        self._gyro_angle_at_nav = angle
        nails.step(ds, nav_dt, gyro_turn, yaw_before)
        if self._mode.nail_correction:
            nails.turn_step(estimate, ds, dyaw, gyro_turn, drift_rate * nav_dt, nav_dt)
            nails.update(self._k * self._dt, truth, estimate, odometry.odometer_m)

    def _guide(self) -> None:
        """The line watch and its response (5), the path follower on the estimate and a
        metrics sample against the truth (6)."""
        estimate = self._estimate
        self._nails.watch(self._k * self._dt, estimate, self._mode.nail_correction)
        self._respond_to_line()
        follower = self._follower
        left, right = follower.steer(estimate.x, estimate.y, estimate.yaw, self._guide_dt)
        self._left.setpoint_rad_s = left / self._r_nominal
        self._right.setpoint_rad_s = right / self._r_nominal
        if self._k == 0:
            return
        x, y, yaw = self._truth.xy_yaw
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(estimate.x)):
            raise TwinDivergedError(f"non-finite pose at t = {self.time_s:.3f} s")
        if not follower.finished:
            self._tracking.sample(
                x,
                y,
                estimate.yaw - yaw,
                estimate.inertial_yaw_rad - yaw,
                follower.progress_m,
            )

    def _respond_to_line(self) -> None:
        """Act on the line's state: halt while the alarm is up, sweep while searching, drive
        normally otherwise."""
        response = self._nails.line.response
        follower = self._follower
        if response == "stop":
            self._sweeping = False
            follower.halt()
        elif response == "sweep":
            self._sweep_for_line()
        elif response == STANDSTILL:
            self._sweeping = False
            follower.halt()
        else:
            if self._sweeping:
                self._sweeping = False
            follower.resume()

    def _sweep_for_line(self) -> None:
        """Head for the next surveyed nail and swing the bar across it; after the configured
        number of nails without a fix, stop with the alarm raised."""
        config = self.config.nail_navigation
        nails = self._nails
        follower = self._follower
        if not self._sweeping:
            self._sweeping = True
            self._sweeps = 0
            # The line is lost: whatever the covariance says, the nail may lie anywhere the
            # sweep reaches.
            nails.open_window(
                self.time_s,
                self._estimate,
                "sweeping for the line",
                widen_to_m=0.5 * nails.capture_range_m,
            )
            nails.line.response = "sweep"
        elif not follower.sweep_done:
            return
        else:
            self._sweeps += 1
        target = self._next_nail_station() if self._sweeps < config.sweep_attempts else None
        if target is None:
            nails.line.give_up(
                self.time_s, self._estimate.pose(), f"no line found at {self._sweeps} nails"
            )
            self._sweeping = False
            follower.halt()
            return
        follower.sweep(target, config.sweep_half_angle_rad, config.sweep_speed_m_s)

    def _next_nail_station(self) -> float | None:
        """The unwrapped station at which the axle puts the bar over the next surveyed nail
        ahead (None if none is left on an open path)."""
        if self._nail_stations is None:
            self._nail_stations = sorted(self.nail_map.stations(self.path))
        if not self._nail_stations:
            return None
        path = self.path
        bar = self.config.magnets.bar_forward_offset_m
        here = self._follower.station_m + self.config.guidance.stop_tolerance_m + 0.01
        if not path.closed:
            ahead = [s - bar for s in self._nail_stations if s - bar > here]
            return ahead[0] if ahead else None
        base = math.floor(here / path.length) * path.length
        for lap in (base, base + path.length, base + 2.0 * path.length):
            for station in self._nail_stations:
                if lap + station - bar > here:
                    return lap + station - bar
        return None

    # ------------------------------------------------------------------------------ snapshot

    def snapshot(self) -> Snapshot:
        """The state now; its nail events are those since the previous snapshot."""
        x, y, yaw = self._truth.xy_yaw
        odometry = self._odometry
        follower = self._follower
        mode = self._mode
        tracking = self._tracking
        estimate = self._estimate
        gyro = self._gyro
        nails = self._nails
        t = self._k * self._dt
        filter_state = self._filter.diagnostics()
        true_yaw = wrap_angle(yaw)
        return Snapshot(
            step=self._k,
            t_s=t,
            seed=self.seed,
            mode=self._mode_name,
            profile=self.config.profile,
            heading_filter=mode.heading_filter,
            fuzzy_pid=mode.fuzzy_pid,
            nail_correction=mode.nail_correction,
            true_pose=Pose(x, y, true_yaw),
            dead_reckoning=Pose(odometry.x, odometry.y, wrap_angle(odometry.yaw)),
            estimate=estimate.pose(),
            true_yaw_rad=true_yaw,
            filtered_yaw_rad=filter_state.heading_rad,
            inertial_yaw_rad=wrap_angle(estimate.inertial_yaw_rad),
            gyro_bias_rad_s=gyro.bias(t),
            injected_drift_rad_s=gyro.injected_bias(t),
            injected_drift=gyro.injected_drift(),
            left=self._left.state(),
            right=self._right.state(),
            filter=filter_state,
            v_cmd_m_s=follower.v_m_s,
            omega_cmd_rad_s=follower.omega_rad_s,
            progress_m=follower.progress_m,
            cross_track_m=tracking.cross_track_m,
            ref_x_m=tracking.ref_x,
            ref_y_m=tracking.ref_y,
            finished=follower.finished,
            metrics=tracking.metrics.snapshot(self._truth.distance_m),
            nail_events=nails.take_events(),
            line=nails.line_status(),
            line_events=nails.take_line_events(),
            stalled=follower.stalled,
        )
