"""The spread of a figure over seeds, and paired reductions between two modes.

The seeds are independent replications of the same experiment, so a figure's mean over seeds
has a Student-t 95 % confidence interval mean ± t₀.₉₇₅(n − 1)·s/√n, with s the sample standard
deviation (ddof = 1). The two modes of a comparison run under the same seeds (common random
numbers: the same gyro, slip and nail noise), so their difference is taken seed by seed.

For distributions over many seeds (the Monte Carlo experiment):

- percentiles by linear interpolation between order statistics (numpy's default);
- the empirical distribution function F̂(v) = #{xᵢ ≤ v} / n;
- a percentile bootstrap interval of the mean: the α/2 and 1 − α/2 quantiles of the means of
  B resamples drawn with replacement, from a fixed seed so that the same data give the same
  interval;
- the Wilson score interval of a proportion p̂ = k/n, which stays inside [0, 1] and keeps its
  coverage near p̂ = 0 where the normal approximation collapses to a point:
  (p̂ + z²/2n ± z·√(p̂(1 − p̂)/n + z²/4n²)) / (1 + z²/n), z = Φ⁻¹(1 − α/2).
"""

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt
import scipy.stats

#: The percentiles the Monte Carlo experiment reports.
PERCENTILES = (50, 90, 95, 99)
#: Bootstrap resamples, and the seed they are drawn from.
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0
#: Resampled values drawn at once by the bootstrap (bounds its memory).
_BOOTSTRAP_CHUNK = 1_000_000


@dataclass(frozen=True, slots=True)
class Spread:
    """Mean, standard deviation, 95 % CI of the mean, median and range of a figure over seeds."""

    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float
    min: float
    max: float
    median: float

    def scaled(self, factor: float) -> "Spread":
        """The same spread in other units (all fields times ``factor``; n unchanged)."""
        lo, hi = sorted((self.ci_low * factor, self.ci_high * factor))
        mn, mx = sorted((self.min * factor, self.max * factor))
        return Spread(
            self.n, self.mean * factor, abs(self.std * factor), lo, hi, mn, mx, self.median * factor
        )

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def spread(values: Sequence[float]) -> Spread:
    """The spread of ``values`` (NaN std and interval for fewer than two values)."""
    data = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    n = int(data.size)
    if n == 0:
        nan = math.nan
        return Spread(0, nan, nan, nan, nan, nan, nan, nan)
    mean = float(np.mean(data))
    if n == 1:
        return Spread(1, mean, math.nan, math.nan, math.nan, mean, mean, mean)
    std = float(np.std(data, ddof=1))
    half = float(scipy.stats.t.ppf(0.975, n - 1)) * std / math.sqrt(n)
    low, high = float(np.min(data)), float(np.max(data))
    return Spread(n, mean, std, mean - half, mean + half, low, high, float(np.median(data)))


def reduction_percent(improved: float, baseline: float) -> float:
    """How much lower ``improved`` is than ``baseline``, in % of the baseline."""
    if not (math.isfinite(improved) and math.isfinite(baseline)) or baseline == 0.0:
        return math.nan
    return 100.0 * (1.0 - improved / baseline)


def paired_reductions(improved: Sequence[float], baseline: Sequence[float]) -> list[float]:
    """Seed-by-seed reductions, %, of two runs under the same seeds."""
    if len(improved) != len(baseline):
        raise ValueError("paired figures need the same seeds on both sides")
    return [reduction_percent(a, b) for a, b in zip(improved, baseline, strict=True)]


def format_spread(s: Spread, digits: int = 2, interval: bool = True) -> str:
    """``mean ± std [ci_low, ci_high]`` (``mean`` alone for a single seed)."""
    if s.n == 0:
        return "n/a"
    if s.n == 1:
        return f"{s.mean:.{digits}f}"
    text = f"{s.mean:.{digits}f} ± {s.std:.{digits}f}"
    if interval:
        text += f" [{s.ci_low:.{digits}f}, {s.ci_high:.{digits}f}]"
    return text


def finite(values: Sequence[float]) -> npt.NDArray[np.float64]:
    """The finite values, as an array."""
    return np.asarray([v for v in values if math.isfinite(v)], dtype=float)


def percentiles(values: Sequence[float], levels: Sequence[int] = PERCENTILES) -> dict[str, float]:
    """``{"50": median, "90": …}`` of the finite values (NaN when there are none)."""
    data = finite(values)
    if data.size == 0:
        return {str(q): math.nan for q in levels}
    found = np.percentile(data, list(levels))
    return {str(q): float(v) for q, v in zip(levels, found, strict=True)}


def ecdf(values: Sequence[float]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The sorted finite values and F̂ at each: i/n for the i-th smallest."""
    data = np.sort(finite(values))
    return data, np.arange(1, data.size + 1, dtype=float) / max(data.size, 1)


def bootstrap_mean_interval(
    values: Sequence[float],
    confidence: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (NaN for fewer than two values)."""
    data = finite(values)
    n = int(data.size)
    if n < 2:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    means = np.empty(resamples)
    chunk = max(1, _BOOTSTRAP_CHUNK // n)
    for start in range(0, resamples, chunk):
        size = min(chunk, resamples - start)
        means[start : start + size] = data[rng.integers(0, n, size=(size, n))].mean(axis=1)
    alpha = 1.0 - confidence
    low, high = np.quantile(means, [alpha / 2.0, 1.0 - alpha / 2.0])
    return float(low), float(high)


@dataclass(frozen=True, slots=True)
class Proportion:
    """``count`` of ``n`` runs, their share and its Wilson score interval."""

    count: int
    n: int
    share: float
    ci_low: float
    ci_high: float

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def wilson_interval(count: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of the proportion ``count / n`` (NaN for n = 0)."""
    if not 0 <= count <= n:
        raise ValueError(f"a count of {count} out of {n}")
    if n == 0:
        return math.nan, math.nan
    z = float(scipy.stats.norm.ppf(1.0 - (1.0 - confidence) / 2.0))
    p = count / n
    z2n = z * z / n
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z / (1.0 + z2n) * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n))
    # At k = 0 and k = n the interval ends exactly at 0 and 1; the formula's rounding may not.
    low = 0.0 if count == 0 else max(0.0, centre - half)
    high = 1.0 if count == n else min(1.0, centre + half)
    return low, high


def proportion(count: int, n: int, confidence: float = 0.95) -> Proportion:
    low, high = wilson_interval(count, n, confidence)
    return Proportion(count, n, count / n if n else math.nan, low, high)
