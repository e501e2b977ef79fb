"""The arithmetic of the twin's hot loops, compiled: the base step (the wheels' speed loops,
motors, gearboxes and encoders, and the true motion of the vehicle they drive), the wheel
odometry and its dead reckoning, the nearest point of a path (and, on it, the path follower's
reference and the metrics' reference point), the path follower's steering law, the metrics'
running figures, and the fix filter's steps, covariance step and variance across the heading.

These functions are the only implementation of what they compute; the classes that model each
part (:class:`~twin.motor.DcMotor`, :class:`~twin.motor.Backlash`,
:class:`~twin.sensors.Encoder`, :class:`~twin.control.IncrementalPid`,
:class:`~twin.control.FuzzyPid`, :class:`~twin.control.FuzzyTuner`,
:class:`~twin.drive.WheelDrive`, :class:`~twin.vehicle.VehicleTruth`,
:class:`~twin.odometry.WheelOdometry`, :class:`~twin.paths.Path`,
:class:`~twin.guidance.PathFollower`, :class:`~twin.metrics.PathReference`,
:class:`~twin.metrics.MetricsAccumulator`, :class:`~twin.fix_filter.FixFilter`) keep their
state and their constants in small arrays, laid out as below, and call them; a function takes
each array with the offset of its part's block in it (0 for a part's own array, the block's
place in a wheel's). The equations are written out, with their sources, in those modules'
docstrings; each function here names its model.

:func:`drive_steps` runs many base steps of both wheels and the vehicle in one call, which is
what makes the base step cheap: a 1 ms step of Python calls costs microseconds, the same step
compiled some tens of nanoseconds. The functions are compiled with numba on first use (and
cached beside this module, or in ``NUMBA_CACHE_DIR``) in IEEE arithmetic, with no fast-math, so
they give the same bits as the same expressions evaluated by Python; ``math.sin``,
``math.cos`` and ``math.sqrt`` call the same C library, and so does ``math.remainder``, which
numba lacks and this module provides (:func:`_remainder_overload`). The one fused multiply-add
is the fix filter's, which sums its matrix products as the BLAS behind numpy does
(:func:`_product`). Functions that allocate nothing are compiled without numba's reference
counting (:func:`_uncounted`). Keeping every compiled function in this one module keeps numba's
cache, which is kept per source file, from holding one compiled against an older version of
another.

The nail correction's reading is compiled too: the look-up of the nails under the sensor bar
in the nail map's grid (:class:`~twin.nails.NailMap` lays its grid out as arrays), the bar's
two fields and output chain (:class:`~twin.magnets.SensorBar` keeps its constants in one), and
the guidance rate's watch of the estimated bar (σ across the path and the map nails near it).
"""

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
import numpy.typing as npt
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic, overload, register_jitable

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_Function = TypeVar("_Function", bound=Callable[..., Any])


def kept_in(into: FloatArray, at: int, values: FloatArray) -> FloatArray:
    """``into[at : at + values.size]`` holding ``values``: the block a part keeps its array in
    from now on."""
    block = into[at : at + values.size]
    block[:] = values
    return block


class ArrayPart:
    """A part whose constants (``_c``) and, where it has them, float state (``_x``) are the small
    arrays the functions here read. A drive train gathers its parts' arrays into blocks of two
    of its own, so that one call steps them all: :meth:`_keep_in`."""

    __slots__ = ("_c", "_x")

    _c: FloatArray
    _x: FloatArray

    def _keep_in(
        self,
        params: FloatArray,
        params_at: int,
        state: FloatArray | None = None,
        state_at: int = 0,
    ) -> None:
        """Keep the constants from ``params[params_at]`` on (and the state from
        ``state[state_at]``), in blocks of their own size, with the values they hold now."""
        self._c = kept_in(params, params_at, self._c)
        if state is not None:
            self._x = kept_in(state, state_at, self._x)


def _compiled(function: _Function) -> _Function:
    """``function`` compiled on its first call (and cached), with its signature kept for
    type checking."""
    return cast(_Function, njit(cache=True)(function))


def _jitable(function: _Function) -> _Function:
    """``function`` as it is for Python callers, and compiled into the compiled functions that
    call it (one source for both: small enough that a compiled call from Python would cost
    more than its arithmetic)."""
    return cast(_Function, register_jitable(function))


def _uncounted(function: _Function) -> _Function:
    """:func:`_compiled`, without numba's reference counting of arrays (``_nrt=False``), for
    functions that allocate nothing. With the counting, numba wraps every array a Python call
    passes in a counted record of its own (about 0.1 µs each), and counts the references the
    base step passes through the branches of the functions inlined into it, where its pass that
    pairs up and drops the counting cannot reach (numba issue #2350): atomic operations at
    every step, four fifths of :func:`drive_steps`' time. A compiled function called by such
    a function is compiled the same way. ``_nrt`` is one of numba's own options, long-standing
    but left out of its published signature."""
    return cast(_Function, njit(cache=True, _nrt=False)(function))  # type: ignore[call-overload]


def _inlined(function: _Function) -> _Function:
    """:func:`_compiled`, and inlined by numba into the compiled functions that call it: the
    parts of the base step, so that :func:`drive_steps` is one loop with no calls but to the
    fuzzy tuner's (about a fifth less time per step for a few tenths of a second more on the
    first compile). Called from Python it is an ordinary compiled function."""
    return cast(_Function, njit(cache=True, inline="always")(function))


# ------------------------------------------------------------------------------- layouts

#: DC motor (:class:`~twin.motor.DcMotor`), state: current i, motor speed ω_m, the voltage
#: applied over the last step, and whether the command was at the rail (1) or not (0).
MOTOR_I, MOTOR_W, MOTOR_U, MOTOR_SATURATED = range(4)
MOTOR_STATE = 4
#: Its constants: the ZOH matrices Φ (p) and Γ (g), the supply, the deadband and 1/N.
(
    MOTOR_P00,
    MOTOR_P01,
    MOTOR_P10,
    MOTOR_P11,
    MOTOR_G00,
    MOTOR_G01,
    MOTOR_G10,
    MOTOR_G11,
    MOTOR_SUPPLY,
    MOTOR_DEADBAND,
    MOTOR_INV_N,
) = range(11)
MOTOR_PARAMS = 11

#: Backlash (:class:`~twin.motor.Backlash`), state: the wheel's lead over the gearbox's output;
#: constant: half the play.
BACKLASH_LEAD = 0
BACKLASH_STATE = 1
BACKLASH_HALF = 0
BACKLASH_PARAMS = 1

#: Encoder (:class:`~twin.sensors.Encoder`), integer state: the next slot of the speed window,
#: the count, then the window of past counts.
ENCODER_INDEX, ENCODER_COUNT, ENCODER_WINDOW = 0, 1, 2
#: Its constants: counts per radian, and rad/s per count over the window.
ENCODER_COUNTS_PER_RAD, ENCODER_SPEED_GAIN = range(2)
ENCODER_PARAMS = 2

#: Incremental PID (:class:`~twin.control.IncrementalPid`), state: e(k−1), e(k−2), u(k−1) and
#: the gains in use; the fuzzy PID adds the samples left until it tunes again.
PID_E1, PID_E2, PID_U, PID_KP, PID_KI, PID_KD = range(6)
PID_STATE = 6
PID_COUNT = 6
FUZZY_PID_STATE = 7
#: Its constant: the output limit; the fuzzy PID adds the base gains, 1/dt and the tuning
#: period.
PID_LIMIT = 0
PID_PARAMS = 1
FUZZY_KP0, FUZZY_KI0, FUZZY_KD0, FUZZY_INV_DT, FUZZY_PERIOD = range(1, 6)
FUZZY_PID_PARAMS = 6

#: Fuzzy tuner (:class:`~twin.control.FuzzyTuner`), constants: n, the sets' spacing h, 1/h,
#: K_e, K_ec and each output's Δk_max/n.
TUNER_N, TUNER_H, TUNER_INV_H, TUNER_KE, TUNER_KEC, TUNER_SCALE_P, TUNER_SCALE_I, TUNER_SCALE_D = (
    range(8)
)
TUNER_PARAMS = 8
#: Its tables, rows by 49 cells (7·row of e + column of ec): each output's value at the
#: strongest rule's full strength and its slope with 1 − strength (Δkp, then Δki, then Δkd),
#: then each output's label index (0 = NB … 6 = PB).
TABLE_BASE_P, TABLE_SLOPE_P, TABLE_BASE_I, TABLE_SLOPE_I, TABLE_BASE_D, TABLE_SLOPE_D = range(6)
TABLE_LABELS = 6
TABLE_ROWS = 9

#: Wheel drive (:class:`~twin.drive.WheelDrive`), state: the wheel's angle, the gearbox
#: output's, the encoder's windowed speed, the voltage commanded, the set point, whether the
#: fuzzy controller runs (1) or the plain one (0); then the motor's, the plain PID's, the fuzzy
#: PID's and the backlash's states.
WHEEL_ANGLE, WHEEL_OUTPUT_ANGLE, WHEEL_MEASURED, WHEEL_VOLTAGE, WHEEL_SETPOINT, WHEEL_FUZZY = range(
    6
)
WHEEL_MOTOR = 6
WHEEL_PLAIN = WHEEL_MOTOR + MOTOR_STATE
WHEEL_FUZZY_PID = WHEEL_PLAIN + PID_STATE
WHEEL_BACKLASH = WHEEL_FUZZY_PID + FUZZY_PID_STATE
WHEEL_STATE = WHEEL_BACKLASH + BACKLASH_STATE
#: Its constants: dt, whether there is backlash (1) or not (0); then the motor's, the plain
#: PID's, the fuzzy PID's, the tuner's, the backlash's and the encoder's.
WHEEL_DT, WHEEL_HAS_BACKLASH = range(2)
WHEEL_P_MOTOR = 2
WHEEL_P_PLAIN = WHEEL_P_MOTOR + MOTOR_PARAMS
WHEEL_P_FUZZY_PID = WHEEL_P_PLAIN + PID_PARAMS
WHEEL_P_TUNER = WHEEL_P_FUZZY_PID + FUZZY_PID_PARAMS
WHEEL_P_BACKLASH = WHEEL_P_TUNER + TUNER_PARAMS
WHEEL_P_ENCODER = WHEEL_P_BACKLASH + BACKLASH_PARAMS
WHEEL_PARAMS = WHEEL_P_ENCODER + ENCODER_PARAMS

#: Vehicle truth (:class:`~twin.vehicle.VehicleTruth`), state: x, y, yaw, the distance
#: driven and the last two slip draws; constants: the wheels' true radii, the true track and
#: the slip variance per metre.
TRUTH_X, TRUTH_Y, TRUTH_YAW, TRUTH_DISTANCE, TRUTH_DRAW_LEFT, TRUTH_DRAW_RIGHT = range(6)
TRUTH_STATE = 6
TRUTH_R_LEFT, TRUTH_R_RIGHT, TRUTH_TRACK, TRUTH_SLIP_VARIANCE = range(4)
TRUTH_PARAMS = 4


# --------------------------------------------------------------------------------- motor


@_inlined
def motor_step(
    x: FloatArray, xo: int, c: FloatArray, co: int, voltage: float, load_torque_nm: float
) -> float:
    """One exact-ZOH step of the DC motor (:mod:`twin.motor`): the command clipped to the
    supply, less the deadband, held over dt; the new wheel speed ω_m/N, rad/s."""
    u_max = c[co + MOTOR_SUPPLY]
    if -u_max < voltage < u_max:
        u = voltage
        x[xo + MOTOR_SATURATED] = 0.0
    elif voltage >= u_max:
        u = u_max
        x[xo + MOTOR_SATURATED] = 1.0
    elif voltage <= -u_max:
        u = -u_max
        x[xo + MOTOR_SATURATED] = 1.0
    else:
        raise ValueError("motor voltage is NaN")
    deadband = c[co + MOTOR_DEADBAND]
    if deadband > 0.0:
        if u > deadband:
            u -= deadband
        elif u < -deadband:
            u += deadband
        else:
            u = 0.0
    i = x[xo + MOTOR_I]
    w = x[xo + MOTOR_W]
    x[xo + MOTOR_I] = (
        c[co + MOTOR_P00] * i
        + c[co + MOTOR_P01] * w
        + c[co + MOTOR_G00] * u
        + c[co + MOTOR_G01] * load_torque_nm
    )
    w = (
        c[co + MOTOR_P10] * i
        + c[co + MOTOR_P11] * w
        + c[co + MOTOR_G10] * u
        + c[co + MOTOR_G11] * load_torque_nm
    )
    x[xo + MOTOR_W] = w
    x[xo + MOTOR_U] = u
    return w * c[co + MOTOR_INV_N]


@_inlined
def backlash_turn(x: FloatArray, xo: int, c: FloatArray, co: int, output_turn_rad: float) -> float:
    """The wheel's turn when the gearbox's output turns by ``output_turn_rad`` (kinematic
    backlash, :class:`~twin.motor.Backlash`): θ_w ← clamp(θ_w, θ_g − b/2, θ_g + b/2)."""
    half = c[co + BACKLASH_HALF]
    previous = x[xo + BACKLASH_LEAD]
    lead = previous - output_turn_rad
    if lead > half:
        lead = half
    elif lead < -half:
        lead = -half
    x[xo + BACKLASH_LEAD] = lead
    return lead - previous + output_turn_rad


# ------------------------------------------------------------------------------- encoder


@_inlined
def encoder_sample(n: IntArray, c: FloatArray, co: int, angle_rad: float) -> float:
    """Read the encoder at ``angle_rad`` (:class:`~twin.sensors.Encoder`): the count is the
    floor of the angle in counts; the windowed speed (c_k − c_{k−W})/(W·dt), rad/s."""
    count = math.floor(angle_rad * c[co + ENCODER_COUNTS_PER_RAD])
    n[ENCODER_COUNT] = count
    index = n[ENCODER_INDEX]
    oldest = n[ENCODER_WINDOW + index]
    n[ENCODER_WINDOW + index] = count
    index += 1
    n[ENCODER_INDEX] = 0 if index == n.size - ENCODER_WINDOW else index
    return (count - oldest) * c[co + ENCODER_SPEED_GAIN]


# ------------------------------------------------------------------------ speed control


@_inlined
def pid_step(x: FloatArray, xo: int, c: FloatArray, co: int, e: float) -> float:
    """One sample of the incremental PID, eq. 10 (:mod:`twin.control`), clamped at the output
    limit."""
    e1 = x[xo + PID_E1]
    p = x[xo + PID_KP] * (e - e1)
    i = x[xo + PID_KI] * e
    d = x[xo + PID_KD] * (e - 2.0 * e1 + x[xo + PID_E2])
    u = x[xo + PID_U] + p + i + d
    # Anti-windup: in the incremental form the controller's only memory of its integral is
    # u(k−1). Carrying the clamped value means the integral stops growing while the output
    # sits at the limit, and the first increment of the other sign leaves the limit at once;
    # carrying the unclamped sum would keep accumulating error (windup) and hold the output
    # at the limit long after the error has changed sign.
    u_max = c[co + PID_LIMIT]
    if u > u_max:
        u = u_max
    elif u < -u_max:
        u = -u_max
    elif u != u:
        raise ValueError("PID output is NaN")
    x[xo + PID_E2] = e1
    x[xo + PID_E1] = e
    x[xo + PID_U] = u
    return u


@_inlined
def pid_update(
    x: FloatArray, xo: int, c: FloatArray, co: int, setpoint: float, measurement: float
) -> float:
    """The plain incremental PID's sample on e = set point − measurement."""
    return pid_step(x, xo, c, co, setpoint - measurement)


@_uncounted
def fuzzy_tune(
    c: FloatArray, co: int, tables: FloatArray, e: float, ec: float
) -> tuple[float, float, float]:
    """(Δkp, Δki, Δkd) of the fuzzy tuner (:mod:`twin.control`) for the error ``e`` and its
    rate ``ec``: the strongest rule's output, or the mean of maximum at a tie."""
    n = c[co + TUNER_N]
    inv_h = c[co + TUNER_INV_H]
    x = e * c[co + TUNER_KE]
    if x > n:
        x = n
    elif x < -n:
        x = -n
    y = ec * c[co + TUNER_KEC]
    if y > n:
        y = n
    elif y < -n:
        y = -n
    p = (x + n) * inv_h
    i = int(p)
    if i > 5:
        i = 5
    f = p - i
    q = (y + n) * inv_h
    j = int(q)
    if j > 5:
        j = 5
    g = q - j
    if f == 0.5 or g == 0.5:
        return _fuzzy_tie(c, co, tables, i, f, j, g)
    # The strongest rule is at the nearest peaks; its strength is min of the two memberships.
    if f > 0.5:
        i += 1
    else:
        f = 1.0 - f
    if g > 0.5:
        j += 1
    else:
        g = 1.0 - g
    t = 1.0 - (f if f < g else g)
    cell = 7 * i + j
    return (
        tables[TABLE_BASE_P, cell] + tables[TABLE_SLOPE_P, cell] * t,
        tables[TABLE_BASE_I, cell] + tables[TABLE_SLOPE_I, cell] * t,
        tables[TABLE_BASE_D, cell] + tables[TABLE_SLOPE_D, cell] * t,
    )


@_uncounted
def _fuzzy_tie(
    c: FloatArray, co: int, tables: FloatArray, i: int, f: float, j: int, g: float
) -> tuple[float, float, float]:
    """The general case (rare: an input exactly midway between two peaks): fire the four
    rules, take each output label's strength as the max over its rules, and return the mean of
    maximum, the centroid of the union of the plateaus of the labels at the top strength."""
    cells = (7 * i + j, 7 * i + j + 1, 7 * i + 7 + j, 7 * i + 7 + j + 1)
    weights = (min(1.0 - f, 1.0 - g), min(1.0 - f, g), min(f, 1.0 - g), min(f, g))
    top = max(max(weights[0], weights[1]), max(weights[2], weights[3]))
    return (
        _mean_of_maximum(c, co, tables, cells, weights, top, 0),
        _mean_of_maximum(c, co, tables, cells, weights, top, 1),
        _mean_of_maximum(c, co, tables, cells, weights, top, 2),
    )


@_uncounted
def _mean_of_maximum(
    c: FloatArray,
    co: int,
    tables: FloatArray,
    cells: tuple[int, int, int, int],
    weights: tuple[float, float, float, float],
    top: float,
    output: int,
) -> float:
    """One output of :func:`_fuzzy_tie`: the plateaus of its labels chosen by the rules at
    the top strength, in label order, merged where they overlap; the centroid of their union
    (the mean of their left ends if all are points), scaled."""
    n = c[co + TUNER_N]
    h = c[co + TUNER_H]
    half = h * (1.0 - top)
    chosen = 0
    for rule in range(4):
        if weights[rule] == top:
            chosen |= 1 << int(tables[TABLE_LABELS + output, cells[rule]])
    # Each merged plateau is summed once the next one starts clear of it, and the last at
    # the end: in label order, as a list of them would be.
    length = 0.0
    area = 0.0
    lows = 0.0
    merged = 0
    open_lo = open_hi = 0.0
    for label in range(7):
        if not chosen & (1 << label):
            continue
        lo = max(-n + label * h - half, -n)
        hi = min(-n + label * h + half, n)
        if merged > 0 and lo <= open_hi:
            open_hi = max(open_hi, hi)
            continue
        if merged > 0:
            length += open_hi - open_lo
            area += (open_hi * open_hi - open_lo * open_lo) * 0.5
            lows += open_lo
        open_lo = lo
        open_hi = hi
        merged += 1
    length += open_hi - open_lo
    area += (open_hi * open_hi - open_lo * open_lo) * 0.5
    lows += open_lo
    centre = area / length if length > 0.0 else lows / merged
    return centre * c[co + TUNER_SCALE_P + output]


@_inlined
def fuzzy_pid_update(
    x: FloatArray,
    xo: int,
    c: FloatArray,
    co: int,
    tuner: FloatArray,
    to: int,
    tables: FloatArray,
    setpoint: float,
    measurement: float,
) -> float:
    """The fuzzy PID's sample: every ``tuning_period`` samples the gains become the base gains
    plus the tuner's Δk (clipped at zero), then eq. 10 with them."""
    e = setpoint - measurement
    count = x[xo + PID_COUNT] - 1.0
    if count <= 0.0:
        count = c[co + FUZZY_PERIOD]
        dkp, dki, dkd = fuzzy_tune(
            tuner, to, tables, e, (e - x[xo + PID_E1]) * c[co + FUZZY_INV_DT]
        )
        kp = c[co + FUZZY_KP0] + dkp
        ki = c[co + FUZZY_KI0] + dki
        kd = c[co + FUZZY_KD0] + dkd
        x[xo + PID_KP] = kp if kp > 0.0 else 0.0
        x[xo + PID_KI] = ki if ki > 0.0 else 0.0
        x[xo + PID_KD] = kd if kd > 0.0 else 0.0
    x[xo + PID_COUNT] = count
    return pid_step(x, xo, c, co, e)


# --------------------------------------------------------------------------- wheel drive


@_inlined
def wheel_step(s: FloatArray, p: FloatArray, n: IntArray, tables: FloatArray) -> float:
    """One base step of a drive wheel (:class:`~twin.drive.WheelDrive`): the speed loop on
    the encoder's windowed speed, the motor, the gearbox output's trapezoidal turn
    ½(ω_before + ω_after)·dt, the encoder on it, and the wheel through the backlash; the
    wheel's turn, rad."""
    if s[WHEEL_FUZZY] != 0.0:
        voltage = fuzzy_pid_update(
            s,
            WHEEL_FUZZY_PID,
            p,
            WHEEL_P_FUZZY_PID,
            p,
            WHEEL_P_TUNER,
            tables,
            s[WHEEL_SETPOINT],
            s[WHEEL_MEASURED],
        )
    else:
        voltage = pid_update(s, WHEEL_PLAIN, p, WHEEL_P_PLAIN, s[WHEEL_SETPOINT], s[WHEEL_MEASURED])
    s[WHEEL_VOLTAGE] = voltage
    speed_before = s[WHEEL_MOTOR + MOTOR_W] * p[WHEEL_P_MOTOR + MOTOR_INV_N]
    speed_after = motor_step(s, WHEEL_MOTOR, p, WHEEL_P_MOTOR, voltage, 0.0)
    turn = 0.5 * (speed_before + speed_after) * p[WHEEL_DT]
    if p[WHEEL_HAS_BACKLASH] == 0.0:
        angle = s[WHEEL_ANGLE] + turn
        s[WHEEL_ANGLE] = angle
        s[WHEEL_OUTPUT_ANGLE] = angle
        s[WHEEL_MEASURED] = encoder_sample(n, p, WHEEL_P_ENCODER, angle)
        return turn
    output = s[WHEEL_OUTPUT_ANGLE] + turn
    s[WHEEL_OUTPUT_ANGLE] = output
    s[WHEEL_MEASURED] = encoder_sample(n, p, WHEEL_P_ENCODER, output)
    turn = backlash_turn(s, WHEEL_BACKLASH, p, WHEEL_P_BACKLASH, turn)
    s[WHEEL_ANGLE] += turn
    return turn


# -------------------------------------------------------------------------------- angles

TWO_PI = 2.0 * math.pi


@intrinsic
def _remainder_intrinsic(typing_context: Any, x: Any, y: Any) -> Any:
    """The C library's IEEE remainder of x by y, for compiled callers."""
    signature = types.float64(types.float64, types.float64)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        double = ir.DoubleType()
        function = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(double, [double, double]), "remainder"
        )
        return builder.call(function, args)

    return signature, codegen


_remainder = cast(Callable[[float, float], float], _remainder_intrinsic)


@overload(math.remainder)
def _remainder_overload(x: Any, y: Any) -> Any:
    """``math.remainder`` in compiled code (numba has none): the IEEE remainder is exact, so
    the C library's is Python's to the bit; an infinite x or a zero y raises ValueError, and a
    NaN passes through, as in Python."""
    if not (isinstance(x, types.Float) and isinstance(y, types.Float)):
        return None

    def remainder(x: Any, y: Any) -> Any:
        if x != x:
            return x
        if y != y:
            return y
        if math.isinf(x) or y == 0.0:
            raise ValueError("math domain error")
        return _remainder(x, y)

    return remainder


def wrap_angle(angle_rad: float) -> float:
    """The angle folded into (−π, π]: the IEEE remainder by 2π (exact), with −π taken as π.

    Plain Python for Python callers; compiled callers take :func:`_wrap_angle`, the same
    source compiled."""
    wrapped = math.remainder(angle_rad, TWO_PI)
    return math.pi if wrapped == -math.pi else wrapped


_wrap_angle = _compiled(wrap_angle)


# ------------------------------------------------------------------------------- vehicle


def odometry_increments(
    left_travel_m: float, right_travel_m: float, track_m: float
) -> tuple[float, float]:
    """Eq. 1 in the twin's frame (:mod:`twin.frames`): the midpoint's travel d = (L1 + L2)/2
    and Δyaw = (L2 − L1)/D (−Δθ of :func:`twin.frames.paper_heading_change`, bit for bit).

    Plain Python for Python callers (a compiled call would cost more than the arithmetic);
    compiled callers take :func:`_odometry_increments`, the same source compiled.
    """
    return 0.5 * (left_travel_m + right_travel_m), (right_travel_m - left_travel_m) / track_m


_odometry_increments = _compiled(odometry_increments)


@_jitable
def advance_along_heading(x: float, y: float, yaw: float, distance: float) -> tuple[float, float]:
    """Eqs. 13–14 in the twin's frame (:mod:`twin.frames`): x + d·cos yaw, y + d·sin yaw, yaw
    held over the step."""
    return x + distance * math.cos(yaw), y + distance * math.sin(yaw)


@_jitable
def dead_reckoning_step(
    x: float, y: float, yaw: float, distance: float, delta_yaw: float
) -> tuple[float, float, float]:
    """Eqs. 13–15 in the twin's frame: advance along the heading held over the step, then turn.

    The paper evaluates the heading at the start of the step (θ_{k−1}); the twin does the same so
    that its dead reckoning is the paper's, term for term.
    """
    x_new, y_new = advance_along_heading(x, y, yaw, distance)
    return x_new, y_new, yaw + delta_yaw


#: Wheel odometry (:class:`~twin.odometry.WheelOdometry`), state: the dead-reckoned pose, the
#: odometer and the two encoders' counts at the last step (whole numbers, exact in a float).
ODOMETRY_X, ODOMETRY_Y, ODOMETRY_YAW, ODOMETRY_ODOMETER = range(4)
ODOMETRY_COUNT_LEFT, ODOMETRY_COUNT_RIGHT = 4, 5
ODOMETRY_STATE = 6


@_uncounted
def odometry_step(
    s: FloatArray, count_left: int, count_right: int, metres_per_count: float, track_m: float
) -> tuple[float, float]:
    """One step of the wheel odometry: the wheels' travel since the last counts, eq. 1 and
    eqs. 13–15 on it, the odometer; the travel d and heading change Δyaw."""
    d_left = (count_left - s[ODOMETRY_COUNT_LEFT]) * metres_per_count
    d_right = (count_right - s[ODOMETRY_COUNT_RIGHT]) * metres_per_count
    s[ODOMETRY_COUNT_LEFT] = count_left
    s[ODOMETRY_COUNT_RIGHT] = count_right
    ds, dyaw = _odometry_increments(d_left, d_right, track_m)
    x, y, yaw = dead_reckoning_step(s[ODOMETRY_X], s[ODOMETRY_Y], s[ODOMETRY_YAW], ds, dyaw)
    s[ODOMETRY_X] = x
    s[ODOMETRY_Y] = y
    s[ODOMETRY_YAW] = yaw
    s[ODOMETRY_ODOMETER] += abs(ds)
    return ds, dyaw


@_inlined
def truth_move(
    s: FloatArray,
    p: FloatArray,
    dphi_left: float,
    dphi_right: float,
    draw_left: float,
    draw_right: float,
) -> float:
    """Roll the wheels by the given angles with the slip ``draw_*``·√(σ²·|r·Δφ|) (standard
    normal draws) and move the vehicle along the step's mean heading (:mod:`twin.vehicle`);
    the heading change Δψ."""
    roll_left = p[TRUTH_R_LEFT] * dphi_left
    roll_right = p[TRUTH_R_RIGHT] * dphi_right
    sigma2 = p[TRUTH_SLIP_VARIANCE]
    s[TRUTH_DRAW_LEFT] = draw_left
    s[TRUTH_DRAW_RIGHT] = draw_right
    roll_left += math.sqrt(sigma2 * abs(roll_left)) * draw_left
    roll_right += math.sqrt(sigma2 * abs(roll_right)) * draw_right
    ds, dyaw = _odometry_increments(roll_left, roll_right, p[TRUTH_TRACK])
    yaw = s[TRUTH_YAW]
    mid = yaw + 0.5 * dyaw
    s[TRUTH_X] += ds * math.cos(mid)
    s[TRUTH_Y] += ds * math.sin(mid)
    s[TRUTH_YAW] = yaw + dyaw
    s[TRUTH_DISTANCE] += abs(ds)
    return dyaw


# ---------------------------------------------------------------------------- drive train


#: Drive train (:class:`~twin.drive.DriveTrain`), state: the left wheel's, the right wheel's
#: and the vehicle truth's, one after the other; constants the same way. The wheels' encoder
#: counts are the rows of one integer array, their tuners' tables the first index of another.
DRIVE_LEFT, DRIVE_RIGHT, DRIVE_TRUTH = 0, WHEEL_STATE, 2 * WHEEL_STATE
DRIVE_STATE = DRIVE_TRUTH + TRUTH_STATE
DRIVE_P_LEFT, DRIVE_P_RIGHT, DRIVE_P_TRUTH = 0, WHEEL_PARAMS, 2 * WHEEL_PARAMS
DRIVE_PARAMS = DRIVE_P_TRUTH + TRUTH_PARAMS


@_uncounted
def drive_steps(
    steps: int,
    state: FloatArray,
    params: FloatArray,
    counts: IntArray,
    tables: FloatArray,
    slip_left: FloatArray,
    slip_left_index: int,
    slip_right: FloatArray,
    slip_right_index: int,
) -> None:
    """``steps`` base steps of the left wheel, the right wheel, and the vehicle they move (the
    drive train's arrays, laid out as above), each step's slip the next draw of each wheel's
    stream (from the given indices on)."""
    left_state = state[DRIVE_LEFT:DRIVE_RIGHT]
    right_state = state[DRIVE_RIGHT:DRIVE_TRUTH]
    truth_state = state[DRIVE_TRUTH:DRIVE_STATE]
    left_params = params[DRIVE_P_LEFT:DRIVE_P_RIGHT]
    right_params = params[DRIVE_P_RIGHT:DRIVE_P_TRUTH]
    truth_params = params[DRIVE_P_TRUTH:DRIVE_PARAMS]
    left_counts = counts[0]
    right_counts = counts[1]
    left_tables = tables[0]
    right_tables = tables[1]
    for k in range(steps):
        left = wheel_step(left_state, left_params, left_counts, left_tables)
        right = wheel_step(right_state, right_params, right_counts, right_tables)
        truth_move(
            truth_state,
            truth_params,
            left,
            right,
            slip_left[slip_left_index + k],
            slip_right[slip_right_index + k],
        )


# ---------------------------------------------------------------------------------- paths

#: A path's segments (:class:`~twin.paths.Path`), rows by segment: start x, start y, the
#: vector to the end (x, y), the length and 1/length².
SEGMENT_AX, SEGMENT_AY, SEGMENT_DX, SEGMENT_DY, SEGMENT_LENGTH, SEGMENT_INV_LENGTH2 = range(6)
SEGMENT_ROWS = 6


@_uncounted
def _bisect_right(values: FloatArray, x: float) -> int:
    """Python's ``bisect.bisect_right`` on a sorted array."""
    lo = 0
    hi = values.size
    while lo < hi:
        mid = (lo + hi) // 2
        if x < values[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@_uncounted
def _bisect_left(values: FloatArray, x: float) -> int:
    """Python's ``bisect.bisect_left`` on a sorted array."""
    lo = 0
    hi = values.size
    while lo < hi:
        mid = (lo + hi) // 2
        if values[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@_uncounted
def lap_and_station(
    s_unwrapped: float, length: float, stations: FloatArray, snap: float
) -> tuple[float, float]:
    """The start k·L of the lap an unwrapped station of a closed path lies in, and its station
    within the lap (0 ≤ s < L), put back on a vertex (``stations``) within ``snap`` of it
    (:meth:`twin.paths.Path.lap_and_station`)."""
    if not math.isfinite(s_unwrapped):
        raise ValueError("the station must be finite")
    base = math.floor(s_unwrapped / length) * length
    s = s_unwrapped - base
    i = _bisect_left(stations, s)
    for j in range(i - 1, i + 1):
        if 0 <= j < stations.size and abs(stations[j] - s) <= snap:
            s = stations[j]
            break
    if s >= length:
        base += length
        s -= length
    return base, s


@_uncounted
def _search_range(
    x: float,
    y: float,
    a: float,
    b: float,
    base: float,
    segments: FloatArray,
    stations: FloatArray,
) -> tuple[float, float, int, float]:
    """The nearest point to (x, y) among the in-lap stations a ≤ s ≤ b (0 ≤ a ≤ b ≤ L): its
    station plus ``base``, its squared distance, its segment and its distance along it."""
    last = segments.shape[1] - 1
    i_lo = min(max(_bisect_right(stations, a) - 1, 0), last)
    i_hi = min(max(_bisect_left(stations, b) - 1, i_lo), last)
    best_d2 = math.inf
    best_i = i_lo
    best_t = 0.0
    for i in range(i_lo, i_hi + 1):
        dx = segments[SEGMENT_DX, i]
        dy = segments[SEGMENT_DY, i]
        rx = x - segments[SEGMENT_AX, i]
        ry = y - segments[SEGMENT_AY, i]
        t = (rx * dx + ry * dy) * segments[SEGMENT_INV_LENGTH2, i]
        t_min = 0.0
        t_max = 1.0
        if i == i_lo:
            t_min = (a - stations[i]) / segments[SEGMENT_LENGTH, i]
            if t_min < 0.0:
                t_min = 0.0
        if i == i_hi:
            t_max = (b - stations[i]) / segments[SEGMENT_LENGTH, i]
            if t_max > 1.0:
                t_max = 1.0
            if t_max < t_min:
                t_max = t_min
        if t < t_min:
            t = t_min
        elif t > t_max:
            t = t_max
        ex = rx - t * dx
        ey = ry - t * dy
        d2 = ex * ex + ey * ey
        if d2 < best_d2:
            best_d2 = d2
            best_i = i
            best_t = t
    along = best_t * segments[SEGMENT_LENGTH, best_i]
    return stations[best_i] + along + base, best_d2, best_i, along


@_uncounted
def path_search(
    x: float,
    y: float,
    s_lo: float,
    s_hi: float,
    closed: bool,
    length: float,
    segments: FloatArray,
    stations: FloatArray,
    snap: float,
) -> tuple[float, float, int, float]:
    """Nearest point of a path among the stations s ∈ [s_lo, s_hi]
    (:meth:`twin.paths.Path.search`): (s, squared distance, segment, distance along it)."""
    if s_hi < s_lo:
        s_hi = s_lo
    if not closed:
        a = min(max(s_lo, 0.0), length)
        b = min(max(s_hi, 0.0), length)
        return _search_range(x, y, a, b, 0.0, segments, stations)
    if s_hi - s_lo >= length:
        base = math.floor(s_lo / length) * length
        s_u, d2, i, along = _search_range(x, y, 0.0, length, 0.0, segments, stations)
        s_u += base
        if s_u < s_lo:
            s_u += length
        return s_u, d2, i, along
    base, a = lap_and_station(s_lo, length, stations, snap)
    b = s_hi - base
    if b <= length:
        return _search_range(x, y, a, b, base, segments, stations)
    first = _search_range(x, y, a, length, base, segments, stations)
    second = _search_range(x, y, 0.0, b - length, base + length, segments, stations)
    return first if first[1] <= second[1] else second


@_uncounted
def path_nearest(
    x: float, y: float, segments: FloatArray, stations: FloatArray
) -> tuple[float, float, int, float]:
    """Nearest point of the whole path (one lap of a closed one)."""
    return _search_range(x, y, 0.0, stations[stations.size - 1], 0.0, segments, stations)


@_uncounted
def _point_fields(
    x: float,
    y: float,
    found: tuple[float, float, int, float],
    closed: bool,
    length: float,
    segments: FloatArray,
) -> tuple[float, float, float, float, int]:
    """A search's result as :meth:`twin.paths.Path.nearest_fields` gives it: the station
    (wrapped into [0, L) on a closed path), the point, the signed offset and the segment."""
    s_u, d2, i, along = found
    s = s_u
    if closed:
        s = s_u % length
        if s >= length:
            s = 0.0
    dx = segments[SEGMENT_DX, i]
    dy = segments[SEGMENT_DY, i]
    t = along / segments[SEGMENT_LENGTH, i]
    nx = segments[SEGMENT_AX, i] + t * dx
    ny = segments[SEGMENT_AY, i] + t * dy
    cross = dx * (y - ny) - dy * (x - nx)
    dist = math.sqrt(d2)
    return s, nx, ny, -dist if cross < 0.0 else dist, i


@_uncounted
def _hinted_search(
    x: float,
    y: float,
    hint_s: float,
    window: float,
    closed: bool,
    length: float,
    segments: FloatArray,
    stations: FloatArray,
    snap: float,
) -> tuple[float, float, int, float]:
    """The search over the stations within ``window`` of ``hint_s`` (brought onto the path)."""
    hint = hint_s % length if closed else min(max(hint_s, 0.0), length)
    return path_search(x, y, hint - window, hint + window, closed, length, segments, stations, snap)


@_uncounted
def path_point(
    x: float,
    y: float,
    hint_s: float,
    window: float,
    closed: bool,
    length: float,
    segments: FloatArray,
    stations: FloatArray,
    snap: float,
) -> tuple[float, float, float, float, int]:
    """The nearest point of a path (:meth:`twin.paths.Path.nearest_fields`): (s, x, y, signed
    offset, segment), searched within ``window`` of ``hint_s``, or over the whole path when
    ``window`` is negative."""
    if window < 0.0:
        found = path_nearest(x, y, segments, stations)
    else:
        found = _hinted_search(x, y, hint_s, window, closed, length, segments, stations, snap)
    return _point_fields(x, y, found, closed, length, segments)


@_uncounted
def path_reference(
    x: float,
    y: float,
    progress: float,
    window: float,
    slack: float,
    closed: bool,
    length: float,
    segments: FloatArray,
    stations: FloatArray,
    snap: float,
) -> tuple[float, float, float, float, bool]:
    """The reference point of a moving position (:class:`twin.metrics.PathReference`): the
    nearest point within ``window`` of the progress, re-seated on the whole path's nearest
    point where that is nearer by more than ``slack``; the progress moved to it if it lies
    ahead (by less than half a lap on a closed path). (progress, x_ref, y_ref, signed offset,
    whether it was re-seated.)"""
    s, ref_x, ref_y, cross, _i = _point_fields(
        x,
        y,
        _hinted_search(x, y, progress, window, closed, length, segments, stations, snap),
        closed,
        length,
        segments,
    )
    whole = path_nearest(x, y, segments, stations)
    reseated = math.sqrt(whole[1]) < abs(cross) - slack
    if reseated:
        s, ref_x, ref_y, cross, _i = _point_fields(x, y, whole, closed, length, segments)
    ahead = s - progress
    if closed:
        half = 0.5 * length
        ahead = (ahead + half) % length - half
    if ahead > 0.0:
        progress = s
    return progress, ref_x, ref_y, cross, reseated


#: A path follower's segments (:class:`~twin.guidance.PathFollower`), rows by segment: the unit
#: vector along it (x, y), its heading, and the rounding of the vertex at its start (half-length
#: r, 0 for none, and turn φ) and at its end.
ZONE_UX, ZONE_UY, ZONE_HEADING, ZONE_R_START, ZONE_PHI_START, ZONE_R_END, ZONE_PHI_END = range(7)
ZONE_ROWS = 7


@_uncounted
def guide_reference(
    x: float,
    y: float,
    lo: float,
    hi: float,
    closed: bool,
    length: float,
    segments: FloatArray,
    stations: FloatArray,
    snap: float,
    zones: FloatArray,
) -> tuple[float, float, float, float]:
    """The path follower's reference for the pose (:func:`follower_steer`): the station of
    the nearest point among s ∈ [lo, hi], the signed offset from the line of its segment, and
    the reference heading and curvature (turning linearly with s over a rounded vertex)."""
    s_u, _d2, j, along = path_search(x, y, lo, hi, closed, length, segments, stations, snap)
    # Offset from the segment's line: beyond a stop or behind the last corner the vehicle is
    # measured across the leg it is on, not by its distance to the vertex.
    e = zones[ZONE_UX, j] * (y - segments[SEGMENT_AY, j]) - zones[ZONE_UY, j] * (
        x - segments[SEGMENT_AX, j]
    )
    heading = zones[ZONE_HEADING, j]
    kappa = 0.0
    r0 = zones[ZONE_R_START, j]
    if r0 > 0.0 and along < r0:
        phi = zones[ZONE_PHI_START, j]
        heading += phi * (along - r0) / (2.0 * r0)
        kappa = phi / (2.0 * r0)
    else:
        r1 = zones[ZONE_R_END, j]
        start_end_zone = segments[SEGMENT_LENGTH, j] - r1
        if r1 > 0.0 and along > start_end_zone:
            phi = zones[ZONE_PHI_END, j]
            heading += phi * (along - start_end_zone) / (2.0 * r1)
            kappa = phi / (2.0 * r1)
    return s_u, e, heading, kappa


# -------------------------------------------------------------------------- path follower

#: The path follower's modes (:data:`twin.guidance.Mode`), coded: "drive", "pivot",
#: "finished", "halt", "sweep".
MODE_DRIVE, MODE_PIVOT, MODE_FINISHED, MODE_HALT, MODE_SWEEP = range(5)

#: Path follower (:class:`~twin.guidance.PathFollower`), state: the station of the reference
#: point, the progress, the last corner cleared and the next stop (and whether it ends the
#: run, 1), the last v and ω, the mode (coded as above), whether the next call is the first
#: (1), the point held while turning on the spot (whether there is one, 1, and x, y), whether
#: halted (1), the speed cap, the sweep's station, its turns still to make and whether they
#: are done (1), the clock, when and at what progress the vehicle last moved on, whether
#: stalled (1) and finished (1); what the last command said besides (offset, look-ahead,
#: heading error, left and right wheel speeds); the sweep's targets (relative to the path
#: heading), in the order they are turned to.
(
    FOLLOWER_S,
    FOLLOWER_PROGRESS,
    FOLLOWER_S_CLEAR,
    FOLLOWER_S_STOP,
    FOLLOWER_STOP_FINAL,
    FOLLOWER_V,
    FOLLOWER_OMEGA,
    FOLLOWER_MODE,
    FOLLOWER_FIRST,
    FOLLOWER_HOLDING,
    FOLLOWER_HOLD_X,
    FOLLOWER_HOLD_Y,
    FOLLOWER_HALTED,
    FOLLOWER_SPEED_CAP,
    FOLLOWER_SWEEP_S,
    FOLLOWER_SWEEP_LEFT,
    FOLLOWER_SWEEP_DONE,
    FOLLOWER_CLOCK,
    FOLLOWER_MOVED_AT,
    FOLLOWER_MOVED_PROGRESS,
    FOLLOWER_STALLED,
    FOLLOWER_FINISHED,
    FOLLOWER_CROSS_TRACK,
    FOLLOWER_LOOKAHEAD,
    FOLLOWER_HEADING_ERROR,
    FOLLOWER_LEFT,
    FOLLOWER_RIGHT,
    FOLLOWER_SWEEP_TARGETS,
) = range(28)
SWEEP_TURNS = 3
FOLLOWER_STATE = FOLLOWER_SWEEP_TARGETS + SWEEP_TURNS
#: Its constants: :class:`~twin.guidance.GuidanceConfig`'s limits and gains, half the track,
#: the planned deceleration, and the path's closed (1) or not, length and vertex snap.
(
    FOLLOWER_P_CRUISE,
    FOLLOWER_P_CREEP,
    FOLLOWER_P_MAX_ACCEL,
    FOLLOWER_P_MAX_DECEL,
    FOLLOWER_P_MAX_YAW_RATE,
    FOLLOWER_P_MAX_YAW_ACCEL,
    FOLLOWER_P_YAW_DECEL_FRACTION,
    FOLLOWER_P_WHEEL_LAG,
    FOLLOWER_P_MAX_WHEEL,
    FOLLOWER_P_LOOKAHEAD_MIN,
    FOLLOWER_P_LOOKAHEAD_MAX,
    FOLLOWER_P_LOOKAHEAD_GAIN,
    FOLLOWER_P_HEADING_GAIN,
    FOLLOWER_P_STOP_TOLERANCE,
    FOLLOWER_P_PIVOT_GAIN,
    FOLLOWER_P_PIVOT_HOLD_GAIN,
    FOLLOWER_P_ALIGN_TOLERANCE,
    FOLLOWER_P_PIVOT_THRESHOLD,
    FOLLOWER_P_SEARCH_MARGIN,
    FOLLOWER_P_ACQUIRE_WINDOW,
    FOLLOWER_P_STALL_AFTER,
    FOLLOWER_P_STALL_DISTANCE,
    FOLLOWER_P_HALF_TRACK,
    FOLLOWER_P_A_PLAN,
    FOLLOWER_P_CLOSED,
    FOLLOWER_P_LENGTH,
    FOLLOWER_P_SNAP,
) = range(27)
FOLLOWER_PARAMS = 27
#: Its speed profile, rows: the breakpoints' stations, the squared cap from each breakpoint to
#: the next (the last column unused), and the squared speed braked back to each breakpoint.
PROFILE_BOUND, PROFILE_CAP2, PROFILE_V2 = range(3)
PROFILE_ROWS = 3


@_uncounted
def follower_steer(
    f: FloatArray,
    p: FloatArray,
    segments: FloatArray,
    stations: FloatArray,
    zones: FloatArray,
    profile: FloatArray,
    x: float,
    y: float,
    yaw: float,
    dt: float,
) -> tuple[float, float, bool]:
    """One call of the path follower (:meth:`twin.guidance.PathFollower.steer`): the reference
    searched around the last station, the mode, and :func:`_follower_law`'s wheel speeds
    (left, right, False); or, where a corner is reached, nothing done (0, 0, True): the
    follower clears the corner (the next stop, the vertex to hold) and calls again from the
    vertex, turning on the spot, so that the search runs from the vertex over the window, on
    the leg beyond it."""
    v_prev = f[FOLLOWER_V]
    # The search runs from the last station over the distance three calls may travel (plus
    # a margin), never behind the last corner cleared nor beyond the next stop; max() and
    # min() written out (the same picks, ties to the first).
    if f[FOLLOWER_FIRST] != 0.0:
        window = p[FOLLOWER_P_ACQUIRE_WINDOW]
    else:
        window = p[FOLLOWER_P_SEARCH_MARGIN] + 3.0 * abs(v_prev) * dt
    s_last = f[FOLLOWER_S]
    lo = s_last - window
    if not lo > f[FOLLOWER_S_CLEAR]:
        lo = f[FOLLOWER_S_CLEAR]
    hi = s_last + window
    if not hi < f[FOLLOWER_S_STOP]:
        hi = f[FOLLOWER_S_STOP]
    s_u, e, psi_r, kappa = guide_reference(
        x,
        y,
        lo,
        hi,
        p[FOLLOWER_P_CLOSED] != 0.0,
        p[FOLLOWER_P_LENGTH],
        segments,
        stations,
        p[FOLLOWER_P_SNAP],
        zones,
    )
    mode = int(f[FOLLOWER_MODE])
    if mode == MODE_HALT:
        mode = MODE_DRIVE
    tolerance = p[FOLLOWER_P_STOP_TOLERANCE]
    creep = p[FOLLOWER_P_CREEP]
    if (
        mode == MODE_DRIVE
        and f[FOLLOWER_SWEEP_LEFT] > 0.0
        and f[FOLLOWER_SWEEP_S] - s_u <= tolerance
        and v_prev <= creep
    ):
        mode = MODE_SWEEP
        f[FOLLOWER_SWEEP_S] = math.inf
        f[FOLLOWER_HOLDING] = 1.0
        f[FOLLOWER_HOLD_X] = x
        f[FOLLOWER_HOLD_Y] = y
    if mode == MODE_DRIVE and f[FOLLOWER_S_STOP] - s_u <= tolerance and v_prev <= creep:
        if f[FOLLOWER_STOP_FINAL] == 0.0:
            return 0.0, 0.0, True
        mode = MODE_FINISHED
        s_u = f[FOLLOWER_S_STOP]
    left, right = _follower_law(f, p, profile, mode, s_u, e, psi_r, kappa, x, y, yaw, dt)
    return left, right, False


@_uncounted
def _follower_law(
    f: FloatArray,
    p: FloatArray,
    profile: FloatArray,
    mode: int,
    s_u: float,
    e: float,
    psi_r: float,
    kappa: float,
    x: float,
    y: float,
    yaw: float,
    dt: float,
) -> tuple[float, float]:
    """The path follower's steering law and limits for the reference (s_u, e, ψ_r, κ) in
    ``mode`` (:mod:`twin.guidance`): the look-ahead, the turns on the spot and their end, the
    speed and yaw-rate targets, rate limited and scaled to the wheels' limit; the state
    advanced (the stall watch too), the wheel speeds (left, right)."""
    v_prev = f[FOLLOWER_V]
    w_prev = f[FOLLOWER_OMEGA]
    # The look-ahead ℓ = clamp(ℓ_min + g·v, ℓ_min, ℓ_max), m.
    ell_min = p[FOLLOWER_P_LOOKAHEAD_MIN]
    ell_max = p[FOLLOWER_P_LOOKAHEAD_MAX]
    ell = ell_min + p[FOLLOWER_P_LOOKAHEAD_GAIN] * v_prev
    if ell > ell_max:
        ell = ell_max
    elif ell < ell_min:
        ell = ell_min
    epsi = _wrap_angle(yaw - psi_r)
    dpsi = _wrap_angle(psi_r - math.atan2(e, ell) - yaw)
    # Turns on the spot aim with the longest look-ahead: the aim is then insensitive to
    # millimetres of offset, and once aligned the driving law never asks for another turn.
    dpsi_spot = _wrap_angle(psi_r - math.atan2(e, ell_max) - yaw)
    mode = _follower_next_mode(f, p, mode, dpsi_spot, v_prev, w_prev)
    if mode == MODE_SWEEP:
        dpsi_spot = _follower_sweep_turn(f, p, psi_r, yaw, v_prev, w_prev)
        mode = MODE_SWEEP if f[FOLLOWER_SWEEP_LEFT] > 0.0 else MODE_PIVOT
    if f[FOLLOWER_HALTED] != 0.0 and mode != MODE_FINISHED:
        mode = MODE_HALT
    turning = mode in (MODE_PIVOT, MODE_SWEEP)
    v_t = _follower_speed_target(f, p, profile, mode, s_u, x, y, yaw, dpsi, v_prev, dt)
    # The speed within |Δv| ≤ a·T of the last (a bound taken only when strictly past it, as
    # min and max do), and not backwards but to hold a pivot.
    v = v_t
    v_low = v_prev - p[FOLLOWER_P_MAX_DECEL] * dt
    if v_low > v:
        v = v_low
    v_high = v_prev + p[FOLLOWER_P_MAX_ACCEL] * dt
    if v_high < v:
        v = v_high
    if v < 0.0 and not turning:
        v = 0.0
    w_t = _follower_yaw_rate_target(p, mode, v, e, kappa, epsi, dpsi, dpsi_spot, ell, w_prev)
    # The yaw rate within |Δω| ≤ α·T of the last and |ω| ≤ ω_max.
    da = p[FOLLOWER_P_MAX_YAW_ACCEL] * dt
    w = w_t
    w_low = w_prev - da
    if w_low > w:
        w = w_low
    w_high = w_prev + da
    if w_high < w:
        w = w_high
    w_max = p[FOLLOWER_P_MAX_YAW_RATE]
    if w > w_max:
        w = w_max
    elif w < -w_max:
        w = -w_max
    # v and ω scaled down together if a wheel, at |v| + |ω|·D/2, would exceed its limit.
    half_track = p[FOLLOWER_P_HALF_TRACK]
    wheel = abs(v) + abs(w) * half_track
    limit = p[FOLLOWER_P_MAX_WHEEL]
    if wheel > limit:
        scale = limit / wheel
        v *= scale
        w *= scale

    f[FOLLOWER_V] = v
    f[FOLLOWER_OMEGA] = w
    f[FOLLOWER_MODE] = mode
    f[FOLLOWER_S] = s_u
    if s_u > f[FOLLOWER_PROGRESS]:
        f[FOLLOWER_PROGRESS] = s_u
    progress = f[FOLLOWER_PROGRESS]
    finished = mode == MODE_FINISHED and v == 0.0 and w == 0.0
    f[FOLLOWER_FINISHED] = 1.0 if finished else 0.0
    # The stall watch: under ``stall_distance_m`` of progress in the last ``stall_after_s``,
    # unfinished.
    clock = f[FOLLOWER_CLOCK] + dt
    f[FOLLOWER_CLOCK] = clock
    if finished or progress - f[FOLLOWER_MOVED_PROGRESS] >= p[FOLLOWER_P_STALL_DISTANCE]:
        f[FOLLOWER_MOVED_PROGRESS] = progress
        f[FOLLOWER_MOVED_AT] = clock
        f[FOLLOWER_STALLED] = 0.0
    else:
        stalled = clock - f[FOLLOWER_MOVED_AT] >= p[FOLLOWER_P_STALL_AFTER]
        f[FOLLOWER_STALLED] = 1.0 if stalled else 0.0
    f[FOLLOWER_CROSS_TRACK] = e
    f[FOLLOWER_LOOKAHEAD] = ell
    f[FOLLOWER_HEADING_ERROR] = dpsi_spot if turning else dpsi
    left = v - w * half_track
    right = v + w * half_track
    f[FOLLOWER_LEFT] = left
    f[FOLLOWER_RIGHT] = right
    return left, right


@_uncounted
def _follower_aligned(p: FloatArray, heading_error: float, v_prev: float, w_prev: float) -> bool:
    """A turn on the spot is over: the heading error below ``align_tolerance_rad``, and the
    vehicle still (ω within twice what the proportional law asks at the tolerance, v at creep
    speed at most)."""
    tolerance = p[FOLLOWER_P_ALIGN_TOLERANCE]
    return (
        abs(heading_error) < tolerance
        and abs(w_prev) <= 2.0 * p[FOLLOWER_P_PIVOT_GAIN] * tolerance
        and abs(v_prev) <= p[FOLLOWER_P_CREEP]
    )


@_uncounted
def _follower_next_mode(
    f: FloatArray, p: FloatArray, mode: int, dpsi_spot: float, v_prev: float, w_prev: float
) -> int:
    """Whether to turn on the spot: at the first call when misaligned, while driving when the
    heading error exceeds ``pivot_threshold_rad``; a turn ends once aligned and still."""
    if f[FOLLOWER_FIRST] != 0.0:
        f[FOLLOWER_FIRST] = 0.0
        if mode != MODE_FINISHED:
            mode = MODE_PIVOT if abs(dpsi_spot) > p[FOLLOWER_P_ALIGN_TOLERANCE] else MODE_DRIVE
            f[FOLLOWER_HOLDING] = 0.0
    elif mode == MODE_SWEEP:
        return mode
    elif mode == MODE_DRIVE and abs(dpsi_spot) > p[FOLLOWER_P_PIVOT_THRESHOLD]:
        mode = MODE_PIVOT
        f[FOLLOWER_HOLDING] = 0.0  # held where the vehicle has slowed down
    elif mode == MODE_PIVOT and _follower_aligned(p, dpsi_spot, v_prev, w_prev):
        mode = MODE_DRIVE
    return mode


@_uncounted
def _follower_sweep_turn(
    f: FloatArray, p: FloatArray, psi_r: float, yaw: float, v_prev: float, w_prev: float
) -> float:
    """The heading still to turn to the sweep's current target; the next target once aligned
    and still, and the sweep done after the last."""
    left = int(f[FOLLOWER_SWEEP_LEFT])
    target = f[FOLLOWER_SWEEP_TARGETS + SWEEP_TURNS - left]
    dpsi = _wrap_angle(psi_r + target - yaw)
    if _follower_aligned(p, dpsi, v_prev, w_prev):
        left -= 1
        f[FOLLOWER_SWEEP_LEFT] = left
        if left == 0:
            f[FOLLOWER_SWEEP_DONE] = 1.0
            return _wrap_angle(psi_r - yaw)
        target = f[FOLLOWER_SWEEP_TARGETS + SWEEP_TURNS - left]
        dpsi = _wrap_angle(psi_r + target - yaw)
    return dpsi


@_uncounted
def _follower_speed_target(
    f: FloatArray,
    p: FloatArray,
    profile: FloatArray,
    mode: int,
    s_u: float,
    x: float,
    y: float,
    yaw: float,
    dpsi: float,
    v_prev: float,
    dt: float,
) -> float:
    """The speed asked for before the rate limit, m/s: the driving speed, the pivot hold once
    slowed to creep speed for a turn on the spot, or a stop."""
    if mode == MODE_DRIVE:
        v = _follower_driving_speed(f, p, profile, s_u, dpsi, v_prev, dt)
        cap = f[FOLLOWER_SPEED_CAP]
        return cap if cap < v else v
    if mode in (MODE_PIVOT, MODE_SWEEP) and v_prev <= p[FOLLOWER_P_CREEP]:
        return _follower_pivot_hold_speed(f, p, x, y, yaw)
    return 0.0


@_uncounted
def _follower_driving_speed(
    f: FloatArray,
    p: FloatArray,
    profile: FloatArray,
    s_u: float,
    dpsi: float,
    v_prev: float,
    dt: float,
) -> float:
    """The least of the cruise speed, the profile's cap and the braking curve to the next
    stop, times cos Δψ (zero when facing away), m/s."""
    v_t = p[FOLLOWER_P_CRUISE]
    v_prof = _follower_profile_speed(p, profile, s_u)
    if v_prof < v_t:
        v_t = v_prof
    # Brake on the distance left once the wheel loop's lag has been driven out.
    s_stop = f[FOLLOWER_S_STOP]
    sweep_s = f[FOLLOWER_SWEEP_S]
    stop = s_stop if s_stop < sweep_s else sweep_s
    d = stop - s_u - v_prev * p[FOLLOWER_P_WHEEL_LAG]
    if d < math.inf:
        d_left = 0.0 if d < 0.0 else d
        v_brake = math.sqrt(2.0 * p[FOLLOWER_P_A_PLAN] * d_left)
        creep = p[FOLLOWER_P_CREEP]
        if v_brake < creep:
            v_brake = creep
        if v_brake * dt > d:
            v_brake = d_left / dt
        if v_brake < v_t:
            v_t = v_brake
    c = math.cos(dpsi)
    return v_t * c if c > 0.0 else 0.0


@_uncounted
def _follower_profile_speed(p: FloatArray, profile: FloatArray, s_u: float) -> float:
    """The speed profile's cap at the (unwrapped) station: the breakpoint's cap, or the speed
    braked back from the next breakpoint, whichever is less, m/s."""
    s = s_u % p[FOLLOWER_P_LENGTH] if p[FOLLOWER_P_CLOSED] != 0.0 else s_u
    bounds = profile[PROFILE_BOUND]
    k = _bisect_right(bounds, s) - 1
    last = bounds.size - 2
    if k < 0:
        k = 0
    elif k > last:
        k = last
    v2 = profile[PROFILE_V2, k + 1] + 2.0 * p[FOLLOWER_P_A_PLAN] * (bounds[k + 1] - s)
    c2 = profile[PROFILE_CAP2, k]
    if c2 < v2:
        return math.sqrt(c2)
    return math.sqrt(0.0 if v2 < 0.0 else v2)


@_uncounted
def _follower_pivot_hold_speed(
    f: FloatArray, p: FloatArray, x: float, y: float, yaw: float
) -> float:
    """While turning on the spot, v = k·(distance to the pivot point along the heading),
    within ± the creep speed, m/s; the pivot point is where the turn began unless set."""
    # Hold the pivot point along the heading: unequal wheels would walk the vehicle off the
    # vertex while it turns.
    if f[FOLLOWER_HOLDING] == 0.0:
        f[FOLLOWER_HOLDING] = 1.0
        f[FOLLOWER_HOLD_X] = x
        f[FOLLOWER_HOLD_Y] = y
    along = (f[FOLLOWER_HOLD_X] - x) * math.cos(yaw) + (f[FOLLOWER_HOLD_Y] - y) * math.sin(yaw)
    creep = p[FOLLOWER_P_CREEP]
    # min(max(k·along, −creep), creep) written out (the same picks).
    v = p[FOLLOWER_P_PIVOT_HOLD_GAIN] * along
    if -creep > v:
        v = -creep
    if creep < v:
        v = creep
    return v


@_uncounted
def _follower_yaw_rate_target(
    p: FloatArray,
    mode: int,
    v: float,
    e: float,
    kappa: float,
    epsi: float,
    dpsi: float,
    dpsi_spot: float,
    ell: float,
    w_prev: float,
) -> float:
    """The yaw rate asked for before the rate limit, rad/s.

    Turning on the spot: braked along √(2·f_α·α·|Δψ′|) on the angle Δψ′ left after the wheel
    loop's lag, within ω_max and k_p·|Δψ′|. Driving: the steering law (curvature
    feed-forward, the offset's rate and the heading error). Finished or halted: zero.
    """
    if mode in (MODE_FINISHED, MODE_HALT):
        return 0.0
    if mode in (MODE_PIVOT, MODE_SWEEP) and abs(v) <= p[FOLLOWER_P_CREEP]:
        # Likewise the heading still to turn once the lag has been driven out.
        lead = dpsi_spot - w_prev * p[FOLLOWER_P_WHEEL_LAG]
        mag = abs(lead)
        # min() of the three written out (the same pick: a later one only when strictly less).
        w_t = p[FOLLOWER_P_MAX_YAW_RATE]
        braked = math.sqrt(
            2.0 * p[FOLLOWER_P_YAW_DECEL_FRACTION] * p[FOLLOWER_P_MAX_YAW_ACCEL] * mag
        )
        if braked < w_t:
            w_t = braked
        proportional = p[FOLLOWER_P_PIVOT_GAIN] * mag
        if proportional < w_t:
            w_t = proportional
        return -w_t if lead < 0.0 else w_t
    denom = 1.0 - kappa * e
    if denom < 0.5:
        denom = 0.5
    return v * (
        kappa * math.cos(epsi) / denom
        - ell / (ell * ell + e * e) * math.sin(epsi)
        + p[FOLLOWER_P_HEADING_GAIN] / ell * dpsi
    )


# ----------------------------------------------------------------------------- fix filter


@intrinsic
def _fma_intrinsic(typing_context: Any, a: Any, b: Any, c: Any) -> Any:
    """a·b + c rounded once (IEEE fused multiply-add), for compiled callers."""
    signature = types.float64(types.float64, types.float64, types.float64)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        double = ir.DoubleType()
        fma = builder.module.declare_intrinsic(
            "llvm.fma", [double], ir.FunctionType(double, [double, double, double])
        )
        return builder.call(fma, args)

    return signature, codegen


_fma = cast(Callable[[float, float, float], float], _fma_intrinsic)


@_compiled
def _product(A: FloatArray, B: FloatArray, transpose_b: bool) -> FloatArray:
    """A·B (or A·Bᵀ), each entry summed over k in index order with fused multiply-adds from
    zero: the order of OpenBLAS's kernel for small matrices, which numpy's ``@`` calls."""
    n = A.shape[0]
    m = B.shape[0] if transpose_b else B.shape[1]
    inner = A.shape[1]
    C = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(inner):
                acc = _fma(A[i, k], B[j, k] if transpose_b else B[k, j], acc)
            C[i, j] = acc
    return C


@_compiled
def covariance_step(
    P: FloatArray,
    u: float,
    w: float,
    dt: float,
    dturn: float,
    q_xx: float,
    q_xy: float,
    q_yy: float,
    q_heading: float,
    q_bias: float,
) -> None:
    """P = F·P·Fᵀ + Q of the fix filter's propagation (:meth:`twin.fix_filter.FixFilter.flush`),
    in place: F = I but for F[e_x, φ] = u, F[e_y, φ] = w, F[φ, β] = −dt and F[φ, s] = −Δψ_g; Q
    zero but for its position block (q_xx, q_xy, q_yy) and the heading's and the bias's
    variances. The products are summed as numpy's ``F @ P @ F.T`` sums them (:func:`_product`),
    and Q is added to every entry, as ``+ Q`` does, so that the result is that expression's."""
    F = np.eye(P.shape[0])
    F[0, 2] = u
    F[1, 2] = w
    F[2, 3] = -dt
    F[2, 4] = -dturn
    Q = np.zeros(P.shape)
    Q[0, 0] = q_xx
    Q[0, 1] = q_xy
    Q[1, 0] = q_xy
    Q[1, 1] = q_yy
    Q[2, 2] = q_heading
    Q[3, 3] = q_bias
    R = _product(_product(F, P, False), F, True)
    for i in range(R.shape[0]):
        for j in range(R.shape[1]):
            P[i, j] = R[i, j] + Q[i, j]


@_uncounted
def across_variance(P: FloatArray, yaw: float, lever: float) -> float:
    """H·P·Hᵀ of a reading across the heading ``yaw`` at ``lever`` ahead of the axle, for the
    fix filter's five states, H = [−sin ψ, cos ψ, a, 0, 0]
    (:meth:`twin.fix_filter.FixFilter.across_variance`). Summed as numpy's ``h @ P @ h`` sums
    it with the OpenBLAS kernels it ships (to rounding with any other): each entry of H·P with
    fused multiply-adds from H's second term, then its first and its third (the order of the
    vector kernel over the first four columns), and the dot product with H in index order,
    with fused multiply-adds from zero. H's zeros would add exact zeros: they are left out,
    and so are the columns they weigh."""
    h0 = -math.sin(yaw)
    h1 = math.cos(yaw)
    v0 = _fma(lever, P[2, 0], _fma(h0, P[0, 0], h1 * P[1, 0]))
    v1 = _fma(lever, P[2, 1], _fma(h0, P[0, 1], h1 * P[1, 1]))
    v2 = _fma(lever, P[2, 2], _fma(h0, P[0, 2], h1 * P[1, 2]))
    return _fma(v2, lever, _fma(v1, h1, v0 * h0))


#: Fix filter (:class:`~twin.fix_filter.FixFilter`), the navigation steps accumulated since
#: the last flush: the position's sensitivity to the heading (u, w), the time and the gyro's
#: turn, the position block of Q; then the sensitivity g to a drift change since the last fix
#: (e_x, e_y, φ), which a flush keeps. Its constants: q_t and q_n per metre, q_φ and q_β per
#: second.
FIX_U, FIX_W, FIX_DT, FIX_DTURN, FIX_Q_XX, FIX_Q_XY, FIX_Q_YY = range(7)
FIX_G_EX, FIX_G_EY, FIX_G_HEADING = range(7, 10)
FIX_STEPS = 10
FIX_Q_ALONG, FIX_Q_ACROSS, FIX_Q_HEADING, FIX_Q_BIAS = range(4)
FIX_PARAMS = 4


@_uncounted
def fix_step(
    a: FloatArray, q: FloatArray, distance: float, dt: float, gyro_turn: float, yaw: float
) -> None:
    """One navigation step of the fix filter's estimate, accumulated in ``a``
    (:meth:`twin.fix_filter.FixFilter.step`): it travels ``distance`` along ``yaw`` in ``dt``
    while the gyro turns ``gyro_turn``; the sensitivity g carried along."""
    c = math.cos(yaw)
    s = math.sin(yaw)
    # The step's displacement in the floor frame.
    dx = distance * c
    dy = distance * s
    a[FIX_U] -= dy
    a[FIX_W] += dx
    a[FIX_DT] += dt
    a[FIX_DTURN] += gyro_turn
    g_heading = a[FIX_G_HEADING]
    a[FIX_G_EX] -= dy * g_heading
    a[FIX_G_EY] += dx * g_heading
    a[FIX_G_HEADING] = g_heading - dt
    travel = abs(distance)
    if travel > 0.0:
        along = q[FIX_Q_ALONG] * travel
        across = q[FIX_Q_ACROSS] * travel
        # q_t·t·tᵀ + q_n·n·nᵀ with t = (c, s), n = (−s, c)
        a[FIX_Q_XX] += along * c * c + across * s * s
        a[FIX_Q_XY] += (along - across) * c * s
        a[FIX_Q_YY] += along * s * s + across * c * c


@_compiled
def fix_flush(P: FloatArray, a: FloatArray, q: FloatArray) -> None:
    """Apply the steps accumulated in ``a`` to P (:func:`covariance_step`) and clear them
    (:meth:`twin.fix_filter.FixFilter.flush`); nothing when there are none."""
    dt = a[FIX_DT]
    if dt == 0.0 and a[FIX_U] == 0.0 and a[FIX_W] == 0.0:
        return
    covariance_step(
        P,
        a[FIX_U],
        a[FIX_W],
        dt,
        a[FIX_DTURN],
        a[FIX_Q_XX],
        a[FIX_Q_XY],
        a[FIX_Q_YY],
        q[FIX_Q_HEADING] * dt,
        q[FIX_Q_BIAS] * dt,
    )
    for k in range(FIX_G_EX):
        a[k] = 0.0


@_compiled
def fix_across_variance(
    P: FloatArray, a: FloatArray, q: FloatArray, yaw: float, lever: float
) -> float:
    """:func:`fix_flush`, then :func:`across_variance` of the flushed P
    (:meth:`twin.fix_filter.FixFilter.across_variance`)."""
    fix_flush(P, a, q)
    return across_variance(P, yaw, lever)


# --------------------------------------------------------------------------- nail reading

#: Side of the cells of the nail map's lookup grid, m (:class:`~twin.nails.NailMap`): larger
#: than the sensor bar's reach, so that the 3×3 cells around a point hold every nail within it.
NAIL_GRID_CELL_M = 0.25
#: A nail grid laid out for :func:`grid_block` (:attr:`twin.nails.NailMap.true_grid`): the
#: cells in increasing (x, y) order as rows of (cell x, cell y, first member), one more row
#: whose first member ends the last block; and the members, (index, x, y) each, the nails of
#: the 3×3 cells around each cell one after the other.
GRID_CELL_X, GRID_CELL_Y, GRID_FIRST = range(3)
MEMBER_INDEX, MEMBER_X, MEMBER_Y = range(3)
#: Where nails differ in strength or in the floor's height at them, each member also carries
#: what the sensor bar's field constants are over it (:data:`BAR_FIELD_K`, :data:`BAR_H2`).
MEMBER_FIELD_K, MEMBER_H2 = range(3, 5)
#: The look-up of the nails within the bar's reach (:func:`nails_under_bar`): the bar's
#: offset ahead of the axle and its reach squared, m and m²; what it found: the lateral offset
#: of the nearest in the bar frame (NaN without any), m, and the index of the nail under the
#: bar by :meth:`~twin.nails.NailMap.nail_under`'s pick (−1 without any).
NEAR_BAR_OFFSET, NEAR_REACH2, NEAR_LATERAL, NEAR_UNDER = range(4)
NEAR_STATE = 4
#: The sensor bar (:class:`~twin.magnets.SensorBar`): the field constant μ0·m/4π in gauss·m³
#: and the squared height of the sensors over the dipole (the nail in reach's, set by
#: :meth:`~twin.magnets.SensorBar.over_nail`), each channel's offset and lateral position, the
#: read noise's and the drives' σ, and the output chain: field range, gain, mid-supply, LSB
#: and the top ADC code.
BAR_FIELD_K, BAR_H2, BAR_OFFSET_LEFT, BAR_OFFSET_RIGHT, BAR_Y_LEFT, BAR_Y_RIGHT = range(6)
BAR_NOISE, BAR_DRIVE_SIGMA, BAR_CLIP, BAR_GAIN, BAR_MID, BAR_LSB, BAR_TOP = range(6, 13)
BAR_PARAMS = 13
#: One sample of the bar (:class:`~twin.magnets.BarReading`'s fields in their order; the
#: clipped flags as 0 or 1).
READ_FIELD_LEFT, READ_FIELD_RIGHT, READ_U1, READ_U2 = range(4)
READ_CLIPPED_LEFT, READ_CLIPPED_RIGHT, READ_SUM = range(4, 7)
READ_STATE = 7
#: Cell coordinates beyond which a point is taken to lie in no cell of any grid (far beyond
#: the ±1000 m a map may span, and within int64).
_FARTHEST_CELL = 1e15


@_inlined
def grid_block(cells: IntArray, x: float, y: float) -> tuple[int, int]:
    """The members of the nail grid's cell holding (x, y) (the nails of the 3×3 cells around
    it), as the span [first, end) of the members' rows; (0, 0) for a point in no cell, (−1, −1)
    for a point that is not finite."""
    qx = x / NAIL_GRID_CELL_M
    qy = y / NAIL_GRID_CELL_M
    if not (math.isfinite(qx) and math.isfinite(qy)):
        return -1, -1
    if abs(qx) > _FARTHEST_CELL or abs(qy) > _FARTHEST_CELL:
        return 0, 0
    cx = math.floor(qx)
    cy = math.floor(qy)
    count = cells.shape[0] - 1
    lo = 0
    hi = count
    while lo < hi:
        mid = (lo + hi) // 2
        mx = cells[mid, GRID_CELL_X]
        if mx < cx or (mx == cx and cells[mid, GRID_CELL_Y] < cy):
            lo = mid + 1
        else:
            hi = mid
    if lo == count or cells[lo, GRID_CELL_X] != cx or cells[lo, GRID_CELL_Y] != cy:
        return 0, 0
    return cells[lo, GRID_FIRST], cells[lo + 1, GRID_FIRST]


@_uncounted
def nails_under_bar(
    found: FloatArray,
    near: FloatArray,
    cells: IntArray,
    members: FloatArray,
    bar: FloatArray,
    x: float,
    y: float,
    yaw: float,
) -> int:
    """The nails within the bar's reach of the bar ahead of the axle at (x, y, yaw), from a
    nail grid (:func:`grid_block`), with the bar's offset and reach and what was found in
    ``near`` (:meth:`twin.nail_navigation.NailNavigation.update`): their (along,
    lateral) in the bar frame as the first rows of ``found``; how many (−1 for a pose that is
    not finite). The nearest is the first at the least distance, the nail under the bar the
    last; where the members carry the bar's field constants over each nail, the bar's
    (``bar``, :func:`bar_read`'s constants) are set to those of the nail under it
    (:meth:`twin.magnets.SensorBar.over_nail`)."""
    bar_offset = near[NEAR_BAR_OFFSET]
    reach2 = near[NEAR_REACH2]
    c = math.cos(yaw)
    s = math.sin(yaw)
    bar_x = x + bar_offset * c
    bar_y = y + bar_offset * s
    first, end = grid_block(cells, bar_x, bar_y)
    count = 0
    nearest_d2 = math.inf
    nearest_lateral = math.nan
    under = -1.0
    under_d2 = reach2
    under_row = 0
    for row in range(first, end):
        dx = members[row, MEMBER_X] - bar_x
        dy = members[row, MEMBER_Y] - bar_y
        d2 = dx * dx + dy * dy
        if d2 <= reach2:
            lateral = -s * dx + c * dy
            found[count, 0] = c * dx + s * dy
            found[count, 1] = lateral
            count += 1
            if d2 < nearest_d2:
                nearest_d2 = d2
                nearest_lateral = lateral
            if d2 <= under_d2:
                under = members[row, MEMBER_INDEX]
                under_d2 = d2
                under_row = row
    near[NEAR_LATERAL] = nearest_lateral
    near[NEAR_UNDER] = under
    if count > 0 and members.shape[1] > MEMBER_H2:
        bar[BAR_FIELD_K] = members[under_row, MEMBER_FIELD_K]
        bar[BAR_H2] = members[under_row, MEMBER_H2]
    return -1 if first < 0 else count


@_inlined
def _bar_channel(p: FloatArray, field: float) -> tuple[float, float, float]:
    """One channel of the bar's output chain: the field clipped at the field range, then the
    gain onto mid-supply and the ADC's code, clipped at its rails; the field, the voltage and
    whether either clipped (1.0)."""
    clip = p[BAR_CLIP]
    clipped = 0.0
    if field > clip:
        field = clip
        clipped = 1.0
    elif field < -clip:
        field = -clip
        clipped = 1.0
    lsb = p[BAR_LSB]
    top = p[BAR_TOP]
    code = np.rint((p[BAR_MID] + p[BAR_GAIN] * field) / lsb)
    if code <= 0.0:
        u = 0.0
        clipped = 1.0
    elif code >= top:
        u = top * lsb
        clipped = 1.0
    else:
        u = code * lsb
    return field, u, clipped


@_inlined
def bar_output(out: FloatArray, p: FloatArray, f1: float, f2: float) -> float:
    """The bar's output chain (:meth:`twin.magnets.SensorBar._output`), each channel by
    :func:`_bar_channel`, into ``out``; the summed field. Comparisons, in the order of the
    Python they replace, so that a NaN field passes through unclipped; the code rounded half to
    even, as ``round``."""
    f1, u1, clipped_1 = _bar_channel(p, f1)
    f2, u2, clipped_2 = _bar_channel(p, f2)
    total = f1 + f2
    out[READ_FIELD_LEFT] = f1
    out[READ_FIELD_RIGHT] = f2
    out[READ_U1] = u1
    out[READ_U2] = u2
    out[READ_CLIPPED_LEFT] = clipped_1
    out[READ_CLIPPED_RIGHT] = clipped_2
    out[READ_SUM] = total
    return total


@_uncounted
def bar_read(
    out: FloatArray,
    p: FloatArray,
    nails: FloatArray,
    count: int,
    noise_left: float,
    noise_right: float,
    drive_left: float,
    drive_right: float,
) -> float:
    """One sample of the bar on the vehicle (:meth:`twin.magnets.SensorBar.read_near`) into
    ``out``: each channel's offset, its read noise (σ times the standard normal draw) and, with
    the drives' σ above zero, their interference, then the dipole field of each of the first
    ``count`` nails (along, lateral) in ``nails`` at both sensors, B_z = k·(3h² − r²)/r⁵, and
    the output chain (:func:`bar_output`); the summed field."""
    k = p[BAR_FIELD_K]
    h2 = p[BAR_H2]
    y_left = p[BAR_Y_LEFT]
    y_right = p[BAR_Y_RIGHT]
    f1 = p[BAR_OFFSET_LEFT] + p[BAR_NOISE] * noise_left
    f2 = p[BAR_OFFSET_RIGHT] + p[BAR_NOISE] * noise_right
    drive = p[BAR_DRIVE_SIGMA]
    if drive > 0.0:
        f1 += drive * drive_left
        f2 += drive * drive_right
    for i in range(count):
        along = nails[i, 0]
        lateral = nails[i, 1]
        a2h2 = along * along + h2
        dy = lateral - y_left
        r2 = a2h2 + dy * dy
        f1 += k * (3.0 * h2 - r2) / (r2 * r2 * math.sqrt(r2))
        dy = lateral - y_right
        r2 = a2h2 + dy * dy
        f2 += k * (3.0 * h2 - r2) / (r2 * r2 * math.sqrt(r2))
    return bar_output(out, p, f1, f2)


#: The miss watch's look-up (:func:`bar_watch`): the bar's offset ahead of the axle, m, and
#: the square of a little more than the reach within which a map nail counts as passed, m²;
#: the indices of the map nails the estimated bar has within that from ``WATCH_NAILS`` on.
WATCH_BAR_OFFSET, WATCH_REACH2 = range(2)
WATCH_NAILS = 2


@_compiled
def bar_watch(
    w: FloatArray,
    P: FloatArray,
    a: FloatArray,
    q: FloatArray,
    cells: IntArray,
    members: FloatArray,
    x: float,
    y: float,
    yaw: float,
) -> tuple[float, int]:
    """The guidance rate's watch of the estimated bar, the estimate at (x, y, yaw)
    (:meth:`twin.nail_navigation.NailNavigation.watch`): the fix filter's variance across the
    heading at the bar (:func:`fix_across_variance`), and how many surveyed nails of a nail
    grid (:func:`grid_block`) lie within the reach in ``w``, listed there in the grid's order
    (the caller decides at the exact reach: the squared distance here only spares it the
    nails further off). A pose that is not finite lists none."""
    bar_offset = w[WATCH_BAR_OFFSET]
    variance = fix_across_variance(P, a, q, yaw, bar_offset)
    bar_x = x + bar_offset * math.cos(yaw)
    bar_y = y + bar_offset * math.sin(yaw)
    first, end = grid_block(cells, bar_x, bar_y)
    reach2 = w[WATCH_REACH2]
    count = 0
    for row in range(max(first, 0), end):
        dx = members[row, MEMBER_X] - bar_x
        dy = members[row, MEMBER_Y] - bar_y
        if dx * dx + dy * dy < reach2:
            w[WATCH_NAILS + count] = members[row, MEMBER_INDEX]
            count += 1
    return variance, count


# -------------------------------------------------------------------------------- metrics

#: Running figures (:class:`~twin.metrics.MetricsAccumulator`): the sums of |Δx|, |Δy| and of
#: the two heading errors squared, the samples, and the largest cross-track offset and heading
#: error.
METRICS_SUM_DX, METRICS_SUM_DY, METRICS_SUM_H2, METRICS_SUM_I2, METRICS_SAMPLES = range(5)
METRICS_MAX_CROSS_TRACK, METRICS_MAX_HEADING_ERROR = 5, 6
METRICS_STATE = 7


@_uncounted
def metrics_add(
    m: FloatArray,
    dx: float,
    dy: float,
    cross_track: float,
    heading_error: float,
    inertial_heading_error: float,
) -> None:
    """One sample of the running figures (:meth:`twin.metrics.MetricsAccumulator.add`): the
    deviations from the nearest path point, and the two heading errors (wrapped)."""
    m[METRICS_SUM_DX] += abs(dx)
    m[METRICS_SUM_DY] += abs(dy)
    heading_error = _wrap_angle(heading_error)
    inertial_heading_error = _wrap_angle(inertial_heading_error)
    m[METRICS_SUM_H2] += heading_error * heading_error
    m[METRICS_SUM_I2] += inertial_heading_error * inertial_heading_error
    m[METRICS_SAMPLES] += 1.0
    # max() written out (the same pick: the new value only when strictly larger).
    cross_track = abs(cross_track)
    if cross_track > m[METRICS_MAX_CROSS_TRACK]:
        m[METRICS_MAX_CROSS_TRACK] = cross_track
    heading_error = abs(heading_error)
    if heading_error > m[METRICS_MAX_HEADING_ERROR]:
        m[METRICS_MAX_HEADING_ERROR] = heading_error
