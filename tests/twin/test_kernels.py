"""The compiled base step against its parts, the noise streams' blocks against their samples,
and the fix filter's compiled propagation and variance against numpy's products."""

import math

import numpy as np
import pytest

from twin import kernels
from twin.config import TwinConfig
from twin.drive import DriveTrain, WheelDrive
from twin.fix_filter import FixFilter
from twin.noise import NormalStream, take_blocks
from twin.paths import Path, PathConfig
from twin.vehicle import VehicleTruth

CONFIG = TwinConfig()


def _train(seed: int) -> tuple[DriveTrain, WheelDrive, WheelDrive, VehicleTruth]:
    rng = np.random.default_rng(seed)
    vehicle = CONFIG.vehicle
    truth = VehicleTruth(vehicle, NormalStream(rng), NormalStream(rng), 1.0, 2.0, 0.3, rng)
    wheels = [
        WheelDrive(
            CONFIG.motor,
            vehicle.wheel_load_inertia_kgm2,
            CONFIG.encoder,
            CONFIG.speed_control,
            CONFIG.rates.base_dt_s,
        )
        for _ in range(2)
    ]
    return DriveTrain(wheels[0], wheels[1], truth), wheels[0], wheels[1], truth


def test_the_drive_train_steps_as_its_parts_do() -> None:
    """Many steps in one compiled call give, bit for bit, what each part's own step gives, one
    call at a time, across a block of the slip streams and a change of set point and mode."""
    train, left, right, truth = _train(5)
    _, left_alone, right_alone, truth_alone = _train(5)
    for wheel in (left, right, left_alone, right_alone):
        wheel.use_fuzzy(True)
    for setpoints, steps in (((6.0, 9.0), 3000), ((-4.0, 4.0), 2500), ((8.0, 8.0), 1700)):
        for wheel, setpoint in zip(
            (left, right, left_alone, right_alone), setpoints * 2, strict=True
        ):
            wheel.setpoint_rad_s = setpoint
        train.run(steps)
        for _ in range(steps):
            truth_alone.move(left_alone.step(), right_alone.step())
        left.use_fuzzy(False)
        left_alone.use_fuzzy(False)
    assert (truth.x, truth.y, truth.yaw, truth.distance_m) == (
        truth_alone.x,
        truth_alone.y,
        truth_alone.yaw,
        truth_alone.distance_m,
    )
    assert truth.last_slip_draws == truth_alone.last_slip_draws
    for wheel, alone in ((left, left_alone), (right, right_alone)):
        assert wheel.state() == alone.state()
        assert (wheel.angle_rad, wheel.encoder.count) == (alone.angle_rad, alone.encoder.count)


def test_a_stream_s_blocks_are_its_samples() -> None:
    """Samples taken a block at a time (take_block, skip) are those next() would give."""
    one_by_one = NormalStream(np.random.default_rng(3), block_size=64)
    expected = [one_by_one.next() for _ in range(300)]
    mixed = NormalStream(np.random.default_rng(3), block_size=64)
    got: list[float] = []
    while len(got) < 300:
        if len(got) % 3 == 0:
            got.append(mixed.next())
            continue
        block, index = mixed.take_block()
        count = min(50, block.size - index, 300 - len(got))
        got += block[index : index + count].tolist()
        mixed.skip(count)
    assert got == expected


def test_the_covariance_step_is_numpy_s_product() -> None:
    """F·P·Fᵀ + Q compiled equals numpy's ``F @ P @ F.T + Q`` (bit for bit with the OpenBLAS
    kernels numpy ships; to rounding with any other)."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        A = rng.normal(size=(5, 5))
        P = A @ A.T * 1e-4
        u, w = rng.normal(0.0, 0.01, size=2)
        dt, dturn = 0.02 * rng.random(), rng.normal(0.0, 0.1)
        q = rng.random(6) * 1e-6
        F = np.eye(5)
        F[0, 2], F[1, 2], F[2, 3], F[2, 4] = u, w, -dt, -dturn
        Q = np.zeros((5, 5))
        Q[0, 0], Q[0, 1], Q[1, 0], Q[1, 1], Q[2, 2], Q[3, 3] = q[0], q[1], q[1], q[2], q[3], q[4]
        expected = F @ P @ F.T + Q
        got = P.copy()
        kernels.covariance_step(got, u, w, dt, dturn, q[0], q[1], q[2], q[3], q[4])
        np.testing.assert_allclose(got, expected, rtol=1e-13, atol=0.0)


def test_the_variance_across_the_heading_is_numpy_s_product() -> None:
    """H·P·Hᵀ compiled equals numpy's ``h @ P @ h`` for the row of a reading across the heading
    (bit for bit with the OpenBLAS kernels numpy ships; to rounding with any other)."""
    rng = np.random.default_rng(12)
    for _ in range(500):
        A = rng.normal(size=(5, 5)) * 10.0 ** rng.uniform(-5.0, 0.0, size=(5, 5))
        P = A @ A.T
        P[1, 2] *= 1.0 + 1e-6  # as after a propagation, not exactly symmetric
        yaw, lever = rng.uniform(-7.0, 7.0), rng.uniform(0.0, 0.3)
        h = FixFilter.across_row(yaw, lever)
        expected = float(h @ P @ h)
        assert math.isclose(kernels.across_variance(P, yaw, lever), expected, rel_tol=1e-13)


def test_the_compiled_search_takes_the_nearest_station_in_its_window() -> None:
    """On the curve (525 segments), a window of any width finds the point a dense sampling
    of the same window finds nearest."""
    path = Path(PathConfig(preset="curve"))
    rng = np.random.default_rng(2)
    for _ in range(100):
        lo = rng.uniform(-1.0, path.length)
        hi = lo + rng.uniform(0.0, 6.0)
        x, y = path.point_at(rng.uniform(0.0, path.length))
        x += rng.normal(0.0, 0.2)
        y += rng.normal(0.0, 0.2)
        s, d2, segment, along = path.search(x, y, lo, hi)
        stations = np.linspace(min(max(lo, 0.0), path.length), min(hi, path.length), 20001)
        points = path.points_at(stations)
        dense = float(np.min(np.hypot(points[:, 0] - x, points[:, 1] - y)))
        assert math.sqrt(d2) <= dense + 1e-9
        nx, ny = path.point_at(s)
        assert math.isclose(math.hypot(nx - x, ny - y), math.sqrt(d2), abs_tol=1e-9)
        assert 0 <= segment < path.n_segments and along >= 0.0


def test_a_block_drawn_for_a_compiled_loop_is_read_on_by_next() -> None:
    """A block first drawn by take_block (and never listed) gives next() the samples after
    those skipped, and the block after it follows on."""
    expected = NormalStream(np.random.default_rng(4), block_size=32)
    samples = [expected.next() for _ in range(100)]
    stream = NormalStream(np.random.default_rng(4), block_size=32)
    block, index = stream.take_block()
    assert block[index : index + 10].tolist() == samples[:10]
    stream.skip(10)
    assert [stream.next() for _ in range(90)] == samples[10:]


def test_two_streams_taken_together_are_their_samples() -> None:
    """take_blocks hands out both streams' next samples, as many as both blocks still hold
    (at most those asked for), and moves both past them."""
    first_alone = NormalStream(np.random.default_rng(5), block_size=40)
    second_alone = NormalStream(np.random.default_rng(6), block_size=40)
    first_expected = [first_alone.next() for _ in range(7)]
    second_expected = [second_alone.next() for _ in range(200)]
    first = NormalStream(np.random.default_rng(5), block_size=40)
    second = NormalStream(np.random.default_rng(6), block_size=40)
    # The first stream a few samples ahead, so that its block runs out first.
    first_got = [first.next() for _ in range(7)]
    second_got: list[float] = []
    while len(second_got) < 193:
        first_block, first_index, second_block, second_index, count = take_blocks(first, second, 25)
        assert 1 <= count <= 25
        assert count <= first_block.size - first_index and count <= second_block.size - second_index
        first_got += first_block[first_index : first_index + count].tolist()
        second_got += second_block[second_index : second_index + count].tolist()
    first_expected += [first_alone.next() for _ in range(len(first_got) - 7)]
    assert first_got == first_expected
    assert second_got == second_expected[: len(second_got)]
    assert first.next() == first_alone.next()
    assert second.next() == second_expected[len(second_got)]


def test_the_fix_filter_s_compiled_steps_are_its_equations() -> None:
    """The steps accumulated (fix_step) and flushed (fix_flush) are the propagation written
    out in Python, term by term, bit for bit; the variance across the heading is that of the
    flushed P."""
    rng = np.random.default_rng(13)
    q_along, q_across, q_heading, q_bias = 2e-6, 1e-6, 3e-7, 1e-9
    fixes = FixFilter((0.001, 0.002, 0.003, 1e-4, 1e-3), q_along, q_across, q_heading, q_bias)
    P = fixes.P.copy()
    u = w = dt = dturn = q_xx = q_xy = q_yy = g_ex = g_ey = g_heading = 0.0
    for k in range(40):
        distance, step_s = rng.normal(0.005, 0.002), 0.01
        turn, yaw = rng.normal(0.0, 0.01), rng.uniform(-7.0, 7.0)
        fixes.step(distance, step_s, turn, yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        u -= distance * s
        w += distance * c
        dt += step_s
        dturn += turn
        g_ex -= distance * s * g_heading
        g_ey += distance * c * g_heading
        g_heading -= step_s
        along, across = q_along * abs(distance), q_across * abs(distance)
        q_xx += along * c * c + across * s * s
        q_xy += (along - across) * c * s
        q_yy += along * s * s + across * c * c
        if k % 2:
            kernels.covariance_step(
                P, u, w, dt, dturn, q_xx, q_xy, q_yy, q_heading * dt, q_bias * dt
            )
            u = w = dt = dturn = q_xx = q_xy = q_yy = 0.0
            yaw, lever = rng.uniform(-7.0, 7.0), 0.2
            assert fixes.across_variance(yaw, lever) == kernels.across_variance(P, yaw, lever)
            assert np.array_equal(fixes.P, P)
    steps = fixes._steps
    assert (steps[kernels.FIX_G_EX], steps[kernels.FIX_G_EY]) == (g_ex, g_ey)
    assert steps[kernels.FIX_G_HEADING] == g_heading
    fixes.flush()
    assert np.array_equal(fixes.P, P)


def test_the_compiled_wrap_is_python_s_bit_for_bit() -> None:
    """The angle folded into (−π, π] compiled (math.remainder from the C library) is Python's,
    sign of zero included, at random angles, at odd multiples of π (the ties) and beyond; an
    infinite angle raises as in Python and a NaN passes through."""
    rng = np.random.default_rng(14)
    angles = [
        *rng.uniform(-50.0, 50.0, 20000).tolist(),
        *rng.normal(0.0, 4.0, 20000).tolist(),
        *(k * math.pi for k in range(-9, 10)),
        *(k * kernels.TWO_PI for k in range(-9, 10)),
        0.0,
        -0.0,
        5e-324,
        -1e-300,
        1e300,
        -1e300,
    ]
    for angle in angles:
        expected = kernels.wrap_angle(angle)
        got = kernels._wrap_angle(angle)
        assert got == expected and math.copysign(1.0, got) == math.copysign(1.0, expected)
    assert math.isnan(kernels._wrap_angle(math.nan))
    for angle in (math.inf, -math.inf):
        with pytest.raises(ValueError):
            kernels.wrap_angle(angle)
        with pytest.raises(ValueError):
            kernels._wrap_angle(angle)


def test_the_compiled_nearest_point_is_the_search_s_point() -> None:
    """The nearest point's fields (wrapped station, point, signed offset, segment), with a
    window and without, are those of the point at the searched station, on both presets."""
    rng = np.random.default_rng(8)
    for preset in ("trapezoid", "curve"):
        path = Path(PathConfig(preset=preset))
        for _ in range(200):
            x, y = path.point_at(rng.uniform(0.0, path.length))
            x += rng.normal(0.0, 0.3)
            y += rng.normal(0.0, 0.3)
            hint = rng.uniform(-path.length, 2.0 * path.length)
            for hint_s, window in ((None, None), (hint, 0.4)):
                s, nx, ny, cross, _heading, segment = path.nearest_fields(x, y, hint_s, window)
                px, py = path.point_at(s)
                assert math.isclose(px, nx, abs_tol=1e-12) and math.isclose(py, ny, abs_tol=1e-12)
                assert math.isclose(abs(cross), math.hypot(x - nx, y - ny), abs_tol=1e-12)
                dx, dy = path.segment_vectors[segment].tolist()
                assert (cross > 0.0) == (dx * (y - ny) - dy * (x - nx) > 0.0) or cross == 0.0
                assert 0.0 <= s <= path.length
