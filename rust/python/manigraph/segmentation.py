"""Multimodal segmentation with BOCPD: per-modality standardisation and priors from a config,
joint or single-modality runs, and the papers' event-based evaluation (METHODS §2).

A config is a mapping (or TOML file) such as::

    hazard = 0.004          # 1 / theta_h, theta_h = 250 (001 §4.1)
    model = "full"          # "full": joint NIW / Student-t; "diagonal": Normal-Gamma per channel
    kappa = 0.1
    # dof = 120             # default 2 d + 2 for the joint dimension d
    lag = 5
    rule = "threshold"      # or "map"
    threshold = 0.5

    [modalities.ft]
    standardize = true      # z-score each channel over the series
    mean = 0.0              # prior mean of the channels (after standardisation, if on)
    variance = "auto"       # expected within-segment variance per channel, or "auto"

``variance = "auto"`` estimates each channel's within-segment variance from its frame-to-frame
differences (a robust MAD estimate, half the variance of the differences), so that pure-noise
channels and quiet, informative channels each get a prior that fits them.

Unknown keys and out-of-range values raise :class:`manigraph.ConfigError`.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from manigraph._core import (
    Bocpd,
    ConfigError,
    NiwPrior,
    NormalGammaPrior,
    Segmentation,
    ShapeError,
    Standardizer,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

#: The modalities of METHODS §1, in the order they are stacked into the joint signal.
MODALITIES = ("pose", "ft", "electrodes", "vibration")


#: Floor of the automatic variance, in the channel's (standardised) units.
AUTO_VARIANCE_FLOOR = 1e-6


@dataclass(frozen=True)
class ModalityPrior:
    """Prior of one modality's channels. ``variance`` is ``E[Sigma_jj]`` or ``"auto"``."""

    standardize: bool = True
    mean: float = 0.0
    variance: float | str = "auto"

    def __post_init__(self) -> None:
        if not (isinstance(self.mean, int | float) and math.isfinite(self.mean)):
            raise ConfigError(f"mean = {self.mean!r}: must be a finite number")
        if isinstance(self.variance, str):
            if self.variance != "auto":
                raise ConfigError(f'variance = {self.variance!r}: must be > 0 or "auto"')
        elif not (math.isfinite(self.variance) and self.variance > 0):
            raise ConfigError(f"variance = {self.variance}: must be finite and > 0")


def noise_variance(x: np.ndarray) -> np.ndarray:
    """Per-channel within-segment variance from first differences: ``(1.4826 MAD)^2 / 2``.

    Changepoints and slow drifts touch few differences, so the median ignores them."""
    if x.shape[0] < 3:
        return np.full(x.shape[1], AUTO_VARIANCE_FLOOR)
    diff = np.diff(x, axis=0)
    mad = np.median(np.abs(diff - np.median(diff, axis=0)), axis=0)
    return np.maximum((1.4826 * mad) ** 2 / 2.0, AUTO_VARIANCE_FLOOR)


@dataclass(frozen=True)
class SegmentationConfig:
    """Everything that decides a segmentation; the defaults are manigraph's built-in ones."""

    modalities: Mapping[str, ModalityPrior] = field(
        default_factory=lambda: {m: ModalityPrior() for m in MODALITIES}
    )
    hazard: float = 1.0 / 250.0
    model: str = "full"
    kappa: float = 0.1
    dof: float | None = None
    exact: bool = False
    prune_below: float = 1e-8
    max_run_lengths: int | None = None
    rule: str = "threshold"
    threshold: float = 0.5
    lag: int = 5
    min_separation: int = 1

    def __post_init__(self) -> None:
        if not self.modalities:
            raise ConfigError("modalities: at least one modality is needed")
        if self.model not in ("full", "diagonal"):
            raise ConfigError(f'model = {self.model!r}: must be "full" or "diagonal"')
        if self.rule not in ("threshold", "map"):
            raise ConfigError(f'rule = {self.rule!r}: must be "threshold" or "map"')
        if not (0.0 < self.hazard < 1.0):
            raise ConfigError(f"hazard = {self.hazard}: must lie in (0, 1)")
        if not (self.kappa > 0 and math.isfinite(self.kappa)):
            raise ConfigError(f"kappa = {self.kappa}: must be finite and > 0")
        if self.lag < 0:
            raise ConfigError(f"lag = {self.lag}: must be >= 0")

    _SCALARS = (
        "hazard",
        "model",
        "kappa",
        "dof",
        "exact",
        "prune_below",
        "max_run_lengths",
        "rule",
        "threshold",
        "lag",
        "min_separation",
    )

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, where: str = "config") -> SegmentationConfig:
        """Builds a config from a mapping, rejecting unknown keys by name."""
        unknown = set(data) - set(cls._SCALARS) - {"modalities"}
        if unknown:
            raise ConfigError(
                f"{where}: unknown key(s) {sorted(unknown)}; "
                f"allowed: {sorted(cls._SCALARS + ('modalities',))}"
            )
        kwargs: dict[str, Any] = {k: data[k] for k in cls._SCALARS if k in data}
        if "modalities" in data:
            mods = {}
            for name, spec in data["modalities"].items():
                if name not in MODALITIES:
                    raise ConfigError(
                        f"{where}: unknown modality {name!r}; known: {list(MODALITIES)}"
                    )
                spec = dict(spec)
                bad = set(spec) - {"standardize", "mean", "variance"}
                if bad:
                    raise ConfigError(
                        f"{where}: modalities.{name}: unknown key(s) {sorted(bad)}; "
                        "allowed: ['mean', 'standardize', 'variance']"
                    )
                mods[name] = ModalityPrior(**spec)
            kwargs["modalities"] = mods
        try:
            return cls(**kwargs)
        except TypeError as e:  # pragma: no cover - defensive
            raise ConfigError(f"{where}: {e}") from None

    @classmethod
    def from_toml(cls, path: str | Path) -> SegmentationConfig:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise ConfigError(f"{path}: no such config file") from None
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{path}: not valid TOML ({e})") from None
        return cls.from_mapping(data, where=str(path))

    def with_modalities(self, names: Iterable[str]) -> SegmentationConfig:
        """The same config restricted to some modalities (for single-modality comparisons)."""
        names = list(names)
        missing = [n for n in names if n not in self.modalities]
        if missing:
            raise ConfigError(f"modalities {missing} are not in this config")
        return replace(self, modalities={n: self.modalities[n] for n in names})


@dataclass
class SegmentationResult:
    """A segmentation with the standardised joint signal it was computed on."""

    segmentation: Segmentation
    signal: np.ndarray
    columns: dict[str, slice]
    detector: Bocpd

    @property
    def changepoints(self) -> np.ndarray:
        return self.segmentation.changepoints

    def run_length_posterior(self) -> np.ndarray:
        """The exact (T, T) run-length posterior of the same signal."""
        return self.detector.run_length_posterior(self.signal)


def joint_signal(
    signals: Mapping[str, np.ndarray], config: SegmentationConfig
) -> tuple[np.ndarray, dict[str, slice]]:
    """Stacks the config's modalities (standardised where asked) into one (T, d) array."""
    parts, columns, start, frames = [], {}, 0, None
    for name, prior in config.modalities.items():
        if name not in signals:
            raise ConfigError(
                f"modality {name!r} is in the config but not in the signals "
                f"(signals hold {sorted(signals)})"
            )
        x = np.asarray(signals[name], dtype=np.float64)
        if x.ndim != 2:
            raise ShapeError(f"signals[{name!r}]: expected a 2-D array (T, d), got {x.ndim}-D")
        if frames is not None and x.shape[0] != frames:
            raise ShapeError(
                f"signals[{name!r}]: {x.shape[0]} frames, but earlier modalities have {frames}"
            )
        frames = x.shape[0]
        if prior.standardize:
            x = Standardizer.fit(x).transform(x)
        parts.append(x)
        columns[name] = slice(start, start + x.shape[1])
        start += x.shape[1]
    return np.hstack(parts), columns


def build_prior(
    config: SegmentationConfig, columns: Mapping[str, slice], signal: np.ndarray | None = None
) -> NiwPrior | NormalGammaPrior:
    """The joint prior: block-diagonal, each modality's channels with its own mean and variance
    (``"auto"`` variances are estimated from ``signal``, the joint signal)."""
    d = max(s.stop for s in columns.values())
    mean = np.zeros(d)
    variance = np.zeros(d)
    for name, cols in columns.items():
        prior = config.modalities[name]
        mean[cols] = prior.mean
        if prior.variance == "auto":
            if signal is None:
                raise ConfigError(f'modalities.{name}: variance = "auto" needs the signal')
            variance[cols] = noise_variance(signal[:, cols])
        else:
            variance[cols] = prior.variance
    dof = 2.0 * d + 2.0 if config.dof is None else float(config.dof)
    if config.model == "full":
        if dof <= d + 1:
            raise ConfigError(f"dof = {dof}: must be > d + 1 = {d + 1} for a finite E[Sigma]")
        return NiwPrior(
            mean=mean, kappa=config.kappa, dof=dof, scale=np.diag(variance * (dof - d - 1))
        )
    alpha = 3.0 if config.dof is None else 0.5 * (dof - d + 1)
    return NormalGammaPrior(mean=mean, kappa=config.kappa, alpha=alpha, beta=variance * (alpha - 1))


def detector_for(config: SegmentationConfig, prior: NiwPrior | NormalGammaPrior) -> Bocpd:
    return Bocpd(
        prior,
        hazard=config.hazard,
        exact=config.exact,
        prune_below=config.prune_below,
        max_run_lengths=config.max_run_lengths,
        rule=config.rule,
        threshold=config.threshold,
        lag=config.lag,
        min_separation=config.min_separation,
    )


def segment(
    signals: Mapping[str, np.ndarray], config: SegmentationConfig | None = None
) -> SegmentationResult:
    """Segments a multimodal demonstration with the joint model over the config's modalities."""
    config = config or SegmentationConfig()
    signal, columns = joint_signal(signals, config)
    detector = detector_for(config, build_prior(config, columns, signal))
    return SegmentationResult(detector.run(signal), signal, columns, detector)


@dataclass(frozen=True)
class EventScore:
    name: str
    frame: int
    detected: bool
    #: Unmatched changepoints after this event and before the next one's window (001 §4.1's
    #: false positives, attributed to the event that precedes them).
    false_positives: int = 0


@dataclass(frozen=True)
class SegmentationScore:
    """001 §4.1: an event is segmented when a changepoint falls inside its window; any other
    changepoint between two consecutive events is a false positive."""

    events: list[EventScore]
    false_positives: int

    @property
    def success_rate(self) -> float:
        return sum(e.detected for e in self.events) / max(len(self.events), 1)

    @property
    def false_positive_rate(self) -> float:
        """False positives per gap between consecutive events."""
        return self.false_positives / max(len(self.events) - 1, 1)


def score_events(
    changepoints: Iterable[int], events: Iterable[tuple[str, int]], window: int = 10
) -> SegmentationScore:
    """Scores changepoints against labelled events with a +-``window`` frame tolerance."""
    cps = sorted(int(c) for c in changepoints)
    evs = sorted(((n, int(f)) for n, f in events), key=lambda e: e[1])
    used: set[int] = set()
    hits = []
    for _, frame in evs:
        hit = [c for c in cps if abs(c - frame) <= window and c not in used]
        if hit:
            used.add(min(hit, key=lambda c: abs(c - frame)))
        hits.append(bool(hit))
    free = [c for c in cps if c not in used]
    scores = []
    for i, ((name, frame), hit) in enumerate(zip(evs, hits, strict=True)):
        end = evs[i + 1][1] - window if i + 1 < len(evs) else frame + window
        after = sum(1 for c in free if frame - window <= c <= end)
        scores.append(EventScore(name, frame, hit, after))
    fps = sum(e.false_positives for e in scores) if evs else len(cps)
    return SegmentationScore(scores, fps)
