"""Table 2 and Fig. 2 revisited.

**Table 2 with two independently tuned controllers.** The paper's plain PID rises in 13 ms and
overshoots 9.8 %, its fuzzy PID rises in 8 ms and overshoots 2.4 %: no one base design gives
both rows (a fuzzy tuner around a base design starts more softly, so it rises later than its
base, as :mod:`experiments.table2` shows). The paper does not say how either was tuned; most
likely each was tuned on its own, as here. Each controller's free gains minimise the same
criterion on the same bench (the bare motor, a step to 1000 r/min, 1 ms loop on the true
speed, the configuration's motor with its supply and deadband): the integral of time times
absolute error (ITAE) over 0.15 s, by Nelder–Mead from the bench design. For the plain PID the
free gains are kp, ki, kd; for the fuzzy PID its base gains, with its ranges following them by
the bench design's rules (Δkp_max = Δkd_max = kp0/2, Δki_max = ki0/2). Neither is fitted to
the paper's table.

**Fig. 2 with two kinds of inertial-unit error.** The heading course of
:mod:`experiments.heading` with two gyros: the configuration's (bias-dominated: a residual bias
of 0.3 °/s 1σ after warming, a 1 % scale-factor error), and a gyro whose error fluctuates with
the turns, of the kind the paper's Fig. 2 shows (up to about 5°, back and forth): calibrated at
standstill and kept at its temperature (0.02 °/s), but with its sensitivity left at the
datasheet's tolerance, a scale-factor error of 3 % (1σ; PARAMETERS.md: up to 3 %), so that each
turn of the course leaves an error of 3 % of the angle turned, which the turn back undoes. Each
with the Kalman filter alone (nails off) and with the nails, for each profile.
"""

import math
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.optimize

from experiments import figures, heading
from experiments.output import (
    Context,
    Section,
    markdown_table,
    run_variants,
    seeds_note,
    stopped_cell,
    text_table,
    write_json,
    write_text,
)
from experiments.profiles import improved_label, with_profile
from experiments.table2 import BENCH_DURATION_S, PAPER, StepResponse, step_response
from twin import TwinConfig
from twin.control import (
    BENCH_TARGET_MOTOR_RPM,
    FuzzyConfig,
    PidGains,
    SpeedControllerConfig,
    bench_speed_controller_config,
)

#: The gyro whose error fluctuates with the turns (see the module's docstring).
FLUCTUATING_GYRO = {"turn_on_bias_sigma_dps": 0.02, "scale_factor_sigma": 0.03}
GYROS = ("bias-dominated", "fluctuating")
DEG = 180.0 / math.pi
#: The step figure's time axis, s: both tuned loops settle within a few milliseconds.
STEP_FIGURE_S = 0.03
#: Nelder–Mead's budget per controller.
MAX_EVALUATIONS = 400


def itae(response: StepResponse) -> float:
    """∫ t·|e(t)| dt over the logged response, s²·(rad/s)."""
    error = np.abs(response.wheel_rad_s - response.target_rad_s)
    return float(np.trapezoid(response.t_s * error, response.t_s))


def _plain(gains: np.ndarray) -> SpeedControllerConfig:
    kp, ki, kd = (float(max(g, 0.0)) for g in gains)
    return bench_speed_controller_config().model_copy(
        update={"base_gains": PidGains(kp=kp, ki=ki, kd=kd)}
    )


def _fuzzy(gains: np.ndarray) -> SpeedControllerConfig:
    kp, ki, kd = (float(max(g, 0.0)) for g in gains)
    bench = bench_speed_controller_config()
    fuzzy: FuzzyConfig = bench.fuzzy.model_copy(
        update={"dkp_max": kp / 2.0, "dki_max": ki / 2.0, "dkd_max": kp / 2.0}
    )
    return bench.model_copy(update={"base_gains": PidGains(kp=kp, ki=ki, kd=kd), "fuzzy": fuzzy})


def tune(
    config: TwinConfig, build: Callable[[np.ndarray], SpeedControllerConfig], fuzzy: bool
) -> tuple[SpeedControllerConfig, float]:
    """The controller ``build`` makes of the gains that minimise the bench step's ITAE."""
    target = BENCH_TARGET_MOTOR_RPM * 2.0 * math.pi / 60.0 / config.motor.gear_ratio
    start = bench_speed_controller_config().base_gains

    def cost(gains: np.ndarray) -> float:
        if np.any(gains < 0.0) or gains[0] > 1e3 or gains[1] > 1e3 or gains[2] > 1e3:
            return 1e9
        response = step_response(config.motor, build(gains), fuzzy, 0.0, target, BENCH_DURATION_S)
        return itae(response)

    x0 = np.array([start.kp, start.ki, max(start.kd, 0.01)])
    found = scipy.optimize.minimize(
        cost,
        x0,
        method="Nelder-Mead",
        options={"maxfev": MAX_EVALUATIONS, "xatol": 1e-4, "fatol": 1e-9},
    )
    return build(found.x), float(found.fun)


def independent_table2(config: TwinConfig) -> dict[str, Any]:
    """Both controllers tuned apart; their step figures and gains."""
    target = BENCH_TARGET_MOTOR_RPM * 2.0 * math.pi / 60.0 / config.motor.gear_ratio
    result: dict[str, Any] = {}
    for name, build, fuzzy in (("fuzzy PID", _fuzzy, True), ("plain PID", _plain, False)):
        controller, cost = tune(config, build, fuzzy)
        response = step_response(config.motor, controller, fuzzy, 0.0, target, BENCH_DURATION_S)
        result[name] = {
            "gains": controller.base_gains.model_dump(),
            "fuzzy_ranges": controller.fuzzy.model_dump(include={"dkp_max", "dki_max", "dkd_max"})
            if fuzzy
            else None,
            "itae": cost,
            "overshoot_percent": response.overshoot_percent,
            "settling_time_s": response.settling_time_s,
            "rise_time_s": response.rise_time_s,
            "response": response,
        }
    return result


def gyro_config(base: TwinConfig, kind: str) -> TwinConfig:
    if kind == "bias-dominated":
        return base
    return base.model_copy(update={"gyro": base.gyro.model_copy(update=FLUCTUATING_GYRO)})


def run(ctx: Context) -> Section:
    """Run both revisits, write revisit.json, revisit.md and their figures."""
    data = ctx.meta("revisit")
    bench = independent_table2(ctx.config)
    data["table2_independent"] = {
        name: {k: v for k, v in entry.items() if k != "response"} for name, entry in bench.items()
    }
    data["table2_paper"] = {
        name: dict(zip(("overshoot_percent", "settling_time_s", "rise_time_s"), v, strict=True))
        for name, v in PAPER.items()
    }
    rpm = 60.0 / (2.0 * math.pi) * ctx.config.motor.gear_ratio
    figure_files = ["revisit_step_responses.png"]
    figures.step_responses(
        ctx.out / figure_files[0],
        [
            (
                f"independently tuned (ITAE), step to {BENCH_TARGET_MOTOR_RPM:.0f} r/min",
                BENCH_TARGET_MOTOR_RPM,
                {n: (e["response"].t_s, e["response"].wheel_rad_s * rpm) for n, e in bench.items()},
            )
        ],
        "motor speed, r/min",
        until_s=STEP_FIGURE_S,
    )
    t2_header = ["control", "kp / ki / kd", "overshoot", "settling", "rise", "paper"]
    t2_rows = []
    for name, e in bench.items():
        g = e["gains"]
        o, s, r = PAPER[name]
        t2_rows.append(
            [
                name,
                f"{g['kp']:.3f} / {g['ki']:.4f} / {g['kd']:.3f}",
                f"{e['overshoot_percent']:.2f} %",
                f"{1000 * e['settling_time_s']:.1f} ms",
                f"{1000 * e['rise_time_s']:.1f} ms",
                f"{o:.2f} %, {1000 * s:.0f} ms, {1000 * r:.0f} ms",
            ]
        )

    heading_summary: dict[str, Any] = {}
    h_rows = []
    for kind in GYROS:
        heading_summary[kind] = {}
        for profile in ctx.profiles:
            base = gyro_config(with_profile(ctx, profile), kind)
            grouped = run_variants(ctx, heading.variants(base), f"revisit {kind} {profile}")
            summary = heading.summarise(grouped)
            heading_summary[kind][profile] = summary
            for key in ("inertial", "filter", "filter_nails"):
                entry = summary[key]
                h_rows.append(
                    [
                        kind,
                        improved_label(profile),
                        entry["label"],
                        f"{entry['max_deg']['mean']:.2f} (median {entry['max_deg']['median']:.2f})",
                        f"{entry['rms_deg']['mean']:.2f}",
                        stopped_cell(entry["stopped_by_alarm_seeds"], entry["max_deg"]["n"]),
                    ]
                )
            alone = grouped["alone"][0].trace
            nails = grouped["nails"][0].trace
            if alone is not None and nails is not None:
                name = f"revisit_heading_{kind.split('-')[0]}_{profile}.png"
                figures.heading_errors(
                    ctx.out / name,
                    f"{kind} gyro, {profile} profile: heading error (seed {ctx.seeds[0]})",
                    alone,
                    nails,
                    heading.TURN_RATE_LIMITS,
                )
                figure_files.append(name)
    data["heading"] = heading_summary
    data["fluctuating_gyro"] = FLUCTUATING_GYRO
    write_json(ctx.out / "revisit.json", data)
    h_header = [
        "gyro",
        "run of",
        "heading source",
        "max error, °",
        "RMS error, °",
        "stopped with the alarm (figures up to the stop)",
    ]
    caption = (
        "heading error on the course, per-seed max and RMS, means over "
        f"{seeds_note(ctx.seeds)}; the paper: inertial unit up to 5°, filter within 1°"
    )
    console = "\n".join(
        [
            "Table 2 revisited: each controller tuned on its own (ITAE on the bench)",
            text_table(t2_header, t2_rows),
            "",
            f"Fig. 2 revisited: {caption}",
            text_table(h_header, h_rows),
        ]
    )
    md = "\n".join(
        [
            "## Table 2 and Fig. 2 revisited",
            "",
            "Table 2 with the two controllers tuned apart, each minimising the ITAE of the same "
            "bench step over its own gains (the fuzzy PID's ranges following its base gains):",
            "",
            markdown_table(t2_header, t2_rows),
            "",
            f"Fig. 2 with two kinds of gyro error, {caption}:",
            "",
            markdown_table(h_header, h_rows),
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "revisit.md", md)
    return Section("revisit", "Table 2 and Fig. 2 revisited", console, md, figure_files, [])
