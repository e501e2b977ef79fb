"""Same-seed A/B: a second twin in another mode beside the main one, and what they show.

Common random numbers. Each twin spawns its generators from the seed, one per noise source
(gyro white noise and bias walk, wheel slip, nail placement, magnet readings), so two twins on
the same seed, path and nails see the same gyro noise whatever their modes; the difference
between their figures is the modes' difference, not luck.

Joining mid-run. A compare twin added at base step k is built from the run's configuration and
seed and advanced to k, with every gyro drift injected in the run replayed at the step it was
injected at (:func:`caught_up`): it is then in the state it would have had had it run beside the
main twin from the start.

The live reduction is the paper's figure, ``1 − improved / conventional`` on the mean |dx| and
mean |dy| (Table 3), computed from the two twins' running metrics (:func:`reduction`).
"""

from collections.abc import Callable, Sequence

from server.schemas import AxisFigures, MetricsInfo, PaperTable3, Reduction
from twin import GyroDrift, Twin, TwinConfig

#: The name of the compare twin in frames and in the API.
COMPARE = "compare"

#: The paper's Table 3, cm: (mean x deviation, mean y deviation) by path and mode (the same
#: numbers as the experiments' ``experiments.table3.PAPER_CM``; a test keeps them equal).
PAPER_TABLE3_CM: dict[str, dict[str, tuple[float, float]]] = {
    "trapezoid": {"improved": (1.5, 1.7), "conventional": (3.2, 3.8)},
    "curve": {"improved": (2.2, 2.4), "conventional": (3.7, 4.2)},
}

#: A drift injected at a base step of the run.
DriftAt = tuple[int, GyroDrift]


def caught_up(
    factory: Callable[[TwinConfig, int], Twin],
    config: TwinConfig,
    seed: int,
    steps: int,
    drifts: Sequence[DriftAt],
) -> Twin:
    """A twin built from ``config`` and ``seed`` and advanced ``steps`` base steps, with each
    drift set at its step (the nail events of the way there are dropped: they are history)."""
    twin = factory(config, seed)
    done = 0
    for at, drift in drifts:
        if at > done:
            twin.advance(at - done)
            done = at
        twin.set_gyro_drift(drift)
    if steps > done:
        twin.advance(steps - done)
    twin.snapshot()  # clears the events of the catching up
    return twin


def _reduction(improved: float, conventional: float) -> float | None:
    return 1.0 - improved / conventional if conventional > 0.0 else None


def reduction(main: MetricsInfo, compare: MetricsInfo) -> Reduction:
    """``1 − improved / conventional`` per axis, the improved twin being the one in the
    ``improved`` mode (main when neither or both are)."""
    compare_improves = compare.mode.name == "improved" and main.mode.name != "improved"
    improved, conventional = (compare, main) if compare_improves else (main, compare)
    return Reduction(
        x=_reduction(improved.metrics.mean_abs_x_dev_m, conventional.metrics.mean_abs_x_dev_m),
        y=_reduction(improved.metrics.mean_abs_y_dev_m, conventional.metrics.mean_abs_y_dev_m),
        improved="compare" if compare_improves else "main",
        conventional="main" if compare_improves else "compare",
    )


def paper_table3(preset: str | None) -> PaperTable3 | None:
    """The paper's Table 3 for a preset path (None for a path it does not report)."""
    if preset not in ("trapezoid", "curve"):
        return None
    figures = PAPER_TABLE3_CM[preset]
    (ix, iy), (cx, cy) = figures["improved"], figures["conventional"]
    return PaperTable3.model_validate(
        {
            "path": preset,
            "improved_cm": AxisFigures(x=ix, y=iy),
            "conventional_cm": AxisFigures(x=cx, y=cy),
            "reduction": AxisFigures(x=_reduction(ix, cx), y=_reduction(iy, cy)),
        }
    )
