"""Goal (sensory event) detection with ST-HMP features and a linear SVM (001 §3.4, §4.2;
METHODS §6).

A sensorimotor primitive ends in a sensory event; its goal detector tells, from a short window
of tactile signals, whether that event has happened. The data come from segmentation alone, as
in the paper: for every changepoint but the first of a demonstration, the ``window`` frames
centred on it are a positive sample ("goal reached") and ``window`` frames at a random place
between the previous changepoint and this one a negative sample ("not yet"). Each sample is a
list of tactile arrays (``(window, height, width)`` each; on the simulated hand three 7 x 3
electrode arrays and the 22 x 3 vibration array, ``Recording.tactile_arrays``).

:class:`GoalDetector` learns, per array shape, a K-SVD dictionary (100 atoms, sparsity 4) on
3 x 3 neighbourhoods of the standardised arrays, codes every window by Batch-OMP, pools the codes
into ST-HMP features (or HMP, the paper's baseline) and fits a linear SVM.
:func:`cross_validate` runs the paper's 5-fold protocol and reports accuracy overall and per
primitive (the skill a segment was clustered into). Everything heavy runs in the Rust core.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from manigraph._core import (
    EmptyInputError,
    InvalidParameterError,
    NonFiniteError,
    ShapeError,
    hmp_features,
    st_hmp_features,
)
from manigraph.sparse import KSVD
from manigraph.svm import LinearSVC

#: Frames per sample (160 ms at 100 Hz, 001 §4.2).
WINDOW = 16
FEATURES = ("st-hmp", "hmp")
#: Neighbourhood side of the sparse codes (3 x 3 elements, edges replicated).
PATCH = 3


@dataclass
class GoalSamples:
    """Positive and negative windows cut at the changepoints of several demonstrations."""

    arrays: list[NDArray[np.float64]]  # one (N, window, height, width) per tactile array
    label: NDArray[np.int64]  # (N,) 1: the window holds the changepoint, 0: before it
    primitive: NDArray[np.int64]  # (N,) the primitive whose goal the changepoint is, -1 unknown
    demo: NDArray[np.int64]  # (N,)
    start: NDArray[np.int64]  # (N,) first frame of the window
    changepoint: NDArray[np.int64]  # (N,) the changepoint the sample belongs to

    def __len__(self) -> int:
        return int(self.label.shape[0])

    def pair(self) -> NDArray[np.int64]:
        """Which changepoint each sample belongs to, one id per (demonstration, changepoint):
        its positive and its negative window share it."""
        return self.demo * (int(self.changepoint.max()) + 1) + self.changepoint

    def subset(self, index: NDArray[np.int64]) -> GoalSamples:
        return GoalSamples(
            [a[index] for a in self.arrays],
            self.label[index],
            self.primitive[index],
            self.demo[index],
            self.start[index],
            self.changepoint[index],
        )


def _check_arrays(
    arrays: Sequence[np.ndarray], what: str, batched: bool = False
) -> list[np.ndarray]:
    """Tactile arrays, ``(frames, height, width)`` each or ``(N, frames, height, width)`` when
    ``batched``, as float64: they agree on their leading axes, are not empty, are finite."""
    lead = ("sample", "frame") if batched else ("frame",)
    n = len(lead)
    out = [np.asarray(a, dtype=np.float64) for a in arrays]
    if not out:
        raise EmptyInputError(f"{what}: no tactile arrays")
    for k, a in enumerate(out):
        if a.ndim != n + 2:
            axes = ", ".join(f"{x}s" for x in lead)
            raise ShapeError(f"{what}[{k}]: expected ({axes}, height, width), got {a.shape}")
        if a.shape[:n] != out[0].shape[:n]:
            axes = " x ".join(f"{x}s" for x in lead)
            raise ShapeError(
                f"{what}[{k}]: {a.shape[:n]} {axes}, but array 0 has {out[0].shape[:n]}"
            )
        if a.shape[0] == 0:
            raise EmptyInputError(f"{what}[{k}]: no {lead[0]}s")
        bad = np.argwhere(~np.isfinite(a))
        if len(bad):
            *at, i, j = (int(v) for v in bad[0])
            where = ", ".join(f"{x} {v}" for x, v in zip(lead, at, strict=True))
            raise NonFiniteError(f"{what}[{k}]: non-finite value at {where}, element ({i}, {j})")
    return out


def goal_samples(
    demonstrations: Sequence[Sequence[np.ndarray]],
    changepoints: Sequence[Sequence[int]],
    primitives: Sequence[Sequence[int]] | None = None,
    window: int = WINDOW,
    seed: int = 0,
) -> GoalSamples:
    """The paper's samples: ``demonstrations[d]`` is that demonstration's list of tactile arrays
    ``(T, height, width)``; ``changepoints[d]`` its changepoints (frames); ``primitives[d][k]``
    (optional) the primitive that the segment ending at ``changepoints[d][k]`` belongs to.

    A changepoint whose centred window leaves the demonstration, or whose previous segment is
    too short for a negative window that does not overlap the positive one, gives no sample.
    """
    if window < 2:
        raise InvalidParameterError(f"window = {window}: must be at least 2 frames")
    if len(demonstrations) == 0:
        raise EmptyInputError("demonstrations: none given")
    if len(changepoints) != len(demonstrations):
        raise ShapeError(
            f"changepoints: {len(changepoints)} lists for {len(demonstrations)} demonstrations"
        )
    if primitives is not None and len(primitives) != len(demonstrations):
        raise ShapeError(
            f"primitives: {len(primitives)} lists for {len(demonstrations)} demonstrations"
        )
    rng = np.random.default_rng(seed)
    half = window // 2
    cut: list[list[np.ndarray]] = []
    rows: list[tuple[int, int, int, int, int]] = []  # label, primitive, demo, start, changepoint
    shapes = None
    for d, arrays in enumerate(demonstrations):
        arrays = _check_arrays(arrays, f"demonstrations[{d}]")
        if shapes is None:
            shapes = [a.shape[1:] for a in arrays]
        elif [a.shape[1:] for a in arrays] != shapes:
            raise ShapeError(
                f"demonstrations[{d}]: arrays {[a.shape[1:] for a in arrays]}, "
                f"demonstration 0 has {shapes}"
            )
        t = arrays[0].shape[0]
        cps = [int(c) for c in changepoints[d]]
        if cps != sorted(cps) or (cps and (cps[0] < 0 or cps[-1] >= t)):
            raise InvalidParameterError(
                f"changepoints[{d}]: must be increasing frames within 0..{t - 1}, got {cps}"
            )
        prims = list(primitives[d]) if primitives is not None else [-1] * len(cps)
        if len(prims) != len(cps):
            raise ShapeError(f"primitives[{d}]: {len(prims)} entries for {len(cps)} changepoints")
        for k in range(1, len(cps)):
            cp, prev = cps[k], cps[k - 1]
            lo, hi = prev, cp - half - window  # the negative ends where the positive begins
            if cp - half < 0 or cp - half + window > t or hi < lo:
                continue
            neg = int(rng.integers(lo, hi + 1))
            for label, s in ((1, cp - half), (0, neg)):
                cut.append([a[s : s + window] for a in arrays])
                rows.append((label, int(prims[k]), d, s, cp))
    if not rows:
        raise EmptyInputError(
            "no samples: every changepoint but the first needs a segment before it at least "
            f"{window + half} frames long"
        )
    table = np.array(rows, dtype=np.int64)
    stacked = [np.stack([c[k] for c in cut]) for k in range(len(cut[0]))]
    return GoalSamples(stacked, *(table[:, i] for i in range(5)))


@dataclass
class _Scaler:
    mean: np.ndarray
    scale: np.ndarray


class GoalDetector:
    """A goal detector: K-SVD dictionaries, ST-HMP (or HMP) features, a linear SVM.

    One dictionary per array shape (the three electrode arrays share one, the vibration array
    has its own), learned on ``dictionary_patches`` neighbourhoods drawn from the training
    windows. Each array element is standardised by its mean and spread over the training
    windows first: electrodes sit on baselines of thousands of counts that differ per
    electrode, while the events are changes of tens.
    """

    def __init__(
        self,
        features: str = "st-hmp",
        n_atoms: int = 100,
        sparsity: int = 4,
        C: float = 1.0,
        n_iter: int = 10,
        dictionary_patches: int = 10000,
        seed: int = 0,
    ) -> None:
        if features not in FEATURES:
            raise InvalidParameterError(f"features = {features!r}: expected one of {FEATURES}")
        if dictionary_patches < n_atoms:
            raise InvalidParameterError(
                f"dictionary_patches = {dictionary_patches}: at least n_atoms ({n_atoms})"
            )
        self.features, self.n_atoms, self.sparsity = features, n_atoms, sparsity
        self.C, self.n_iter, self.seed = C, n_iter, seed
        self.dictionary_patches = dictionary_patches
        self.dictionaries_: dict[tuple[int, int], np.ndarray] = {}
        self._scalers: list[_Scaler] = []

    # -- fitting ---------------------------------------------------------------------------
    def fit(self, arrays: Sequence[np.ndarray], labels: np.ndarray) -> GoalDetector:
        """``arrays``: one ``(N, window, height, width)`` per tactile array; ``labels`` (N,)."""
        arrays = self._check_batch(arrays, "arrays", fitted=False)
        labels = np.asarray(labels)
        if labels.shape != (arrays[0].shape[0],):
            raise ShapeError(f"labels: shape {labels.shape}, expected ({arrays[0].shape[0]},)")
        if len(np.unique(labels)) < 2:
            raise InvalidParameterError(
                "labels: a goal detector needs positive and negative samples"
            )
        rng = np.random.default_rng(self.seed)
        self._scalers = []
        for a in arrays:
            mean = a.mean(axis=(0, 1))
            sd = a.std(axis=(0, 1))
            # A flat element (no contact there in any window) must not blow noise up.
            floor = max(1e-9, 1e-3 * float(sd.max()))
            self._scalers.append(_Scaler(mean, np.maximum(sd, floor)))
        standard = self._standardise(arrays)
        self.dictionaries_ = {}
        for shape in dict.fromkeys(a.shape[2:] for a in standard):
            patches = np.concatenate([_patches(a) for a in standard if a.shape[2:] == shape])
            if len(patches) < self.n_atoms:
                raise EmptyInputError(
                    f"arrays of shape {shape}: {len(patches)} neighbourhoods, fewer than "
                    f"n_atoms ({self.n_atoms}); give more windows or fewer atoms"
                )
            take = min(self.dictionary_patches, len(patches))
            patches = patches[rng.choice(len(patches), take, replace=False)]
            ksvd = KSVD(self.n_atoms, self.sparsity, self.n_iter, seed=self.seed)
            self.dictionaries_[shape] = ksvd.fit(patches).dictionary_
        self.svm_ = LinearSVC(C=self.C, seed=self.seed).fit(self._features(standard), labels)
        self.classes_ = self.svm_.classes_
        return self

    # -- prediction --------------------------------------------------------------------------
    def transform(self, arrays: Sequence[np.ndarray]):
        """The feature matrix (scipy CSR, N x features) of a batch of windows."""
        arrays = self._check_batch(arrays, "arrays", fitted=True)
        return self._features(self._standardise(arrays))

    def decision_function(self, arrays: Sequence[np.ndarray]) -> NDArray[np.float64]:
        x = self.transform(arrays)
        return self.svm_.decision_function(x)

    def predict(self, arrays: Sequence[np.ndarray]) -> NDArray[np.int64]:
        x = self.transform(arrays)
        return self.svm_.predict(x)

    def detects(self, window: Sequence[np.ndarray]) -> bool:
        """Online use: whether one window (a list of ``(window, height, width)`` arrays)
        shows the goal event (is given label 1, the positives of :func:`goal_samples`)."""
        window = _check_arrays(window, "window")
        return bool(self.predict([a[None] for a in window])[0] == 1)

    # -- internals ---------------------------------------------------------------------------
    def _check_batch(self, arrays, what: str, fitted: bool) -> list[np.ndarray]:
        out = _check_arrays(arrays, what, batched=True)
        if fitted:
            if not self._scalers:
                raise InvalidParameterError("the goal detector is not fitted: call fit first")
            expected = [s.mean.shape for s in self._scalers]
            if [a.shape[2:] for a in out] != expected:
                raise ShapeError(
                    f"{what}: arrays {[a.shape[2:] for a in out]}, the detector was fitted on "
                    f"{expected}"
                )
        return out

    def _standardise(self, arrays: list[np.ndarray]) -> list[np.ndarray]:
        return [(a - s.mean) / s.scale for a, s in zip(arrays, self._scalers, strict=True)]

    def _features(self, standard: list[np.ndarray]):
        from scipy import sparse

        encode = st_hmp_features if self.features == "st-hmp" else hmp_features
        rows = []
        for n in range(standard[0].shape[0]):
            parts = [
                encode(a[n], self.dictionaries_[a.shape[2:]], self.sparsity, PATCH)
                for a in standard
            ]
            rows.append(sparse.csr_matrix(np.concatenate(parts)))
        return sparse.vstack(rows, format="csr")


class GoalStream:
    """Online goal detection, as skill execution uses it (001 §3.2: a primitive ends when its
    goal detector fires): the last ``window`` frames of the tactile arrays, fed frame by frame.
    The detector learned windows centred on the event, so it fires about ``window / 2`` frames
    after the event."""

    def __init__(self, detector: GoalDetector, window: int = WINDOW) -> None:
        if window < 2:
            raise InvalidParameterError(f"window = {window}: must be at least 2 frames")
        self.detector, self.window = detector, window
        self._frames: list[list[np.ndarray]] = []

    def reset(self) -> None:
        self._frames.clear()

    def feed(self, arrays: Sequence[np.ndarray], check: bool = True) -> bool:
        """Adds one frame (one ``(height, width)`` array per tactile array); with ``check``,
        returns whether the last ``window`` frames show the goal event."""
        self._frames.append([np.asarray(a, dtype=np.float64) for a in arrays])
        if len(self._frames) > self.window:
            del self._frames[0]
        if not check or len(self._frames) < self.window:
            return False
        window = [np.stack([f[k] for f in self._frames]) for k in range(len(arrays))]
        return self.detector.detects(window)


def _patches(a: np.ndarray) -> np.ndarray:
    """Every element's 3 x 3 neighbourhood (edges replicated) of every frame of every window:
    (N * frames * height * width, 9), in the order the Rust coder reads them."""
    n, t, h, w = a.shape
    r = PATCH // 2
    p = np.pad(a, ((0, 0), (0, 0), (r, r), (r, r)), mode="edge")
    cols = [p[:, :, i : i + h, j : j + w] for i in range(PATCH) for j in range(PATCH)]
    return np.stack(cols, axis=-1).reshape(-1, PATCH * PATCH)


@dataclass
class CrossValidation:
    """Accuracy of a goal detector under k-fold cross-validation."""

    features: str
    accuracy: float  # mean over folds
    accuracy_sd: float  # spread over folds
    fold_accuracy: list[float]
    by_primitive: dict[int, tuple[float, float]] = field(default_factory=dict)  # mean, sd
    samples: int = 0
    per_primitive: bool = False  # one detector per primitive (else one for all)

    def to_mapping(self) -> dict:
        return {
            "features": self.features,
            "accuracy": self.accuracy,
            "accuracy_sd": self.accuracy_sd,
            "fold_accuracy": self.fold_accuracy,
            "samples": self.samples,
            "per_primitive": self.per_primitive,
            "by_primitive": [
                {"primitive": int(k), "accuracy": m, "accuracy_sd": s}
                for k, (m, s) in sorted(self.by_primitive.items())
            ],
        }


def cross_validate(
    samples: GoalSamples,
    features: str = "st-hmp",
    folds: int = 5,
    seed: int = 0,
    per_primitive: bool = False,
    **detector_options,
) -> CrossValidation:
    """The paper's protocol: ``folds``-fold cross-validation, stratified by primitive and
    keeping a changepoint's positive and negative sample in the same fold; the detector
    (standardisation, dictionaries, SVM) is fitted on the training folds alone.

    One detector for every event by default (it learns what a sensory event looks like from
    all primitives' samples); ``per_primitive`` fits one per primitive on its own samples, as
    the paper's primitives each have their goal detector and a robot knows which primitive
    runs (samples of unknown primitive, -1, and primitives with a single changepoint are left
    out then). On the simulated peg the per-primitive detectors are the more accurate
    (``benches/bench_goal_detection.py``): some events (the curved groove's entry and corner)
    look like another primitive's "not yet"."""
    if folds < 2:
        raise InvalidParameterError(f"folds = {folds}: must be at least 2")
    pair = samples.pair()
    changepoints = len(np.unique(pair))
    if changepoints < folds:
        raise EmptyInputError(f"{changepoints} changepoints for {folds} folds: too few samples")
    fold_of = _fold_assignment(samples, folds, seed)
    accs: list[float] = []
    per: dict[int, list[float]] = {}
    kinds: list = [None]
    if per_primitive:  # a primitive needs two changepoints: one to train on, one to test
        kinds = [
            k
            for k in np.unique(samples.primitive)
            if k >= 0 and len(np.unique(pair[samples.primitive == k])) >= 2
        ]
        if not kinds:
            raise EmptyInputError("no primitive has two changepoints: too few samples")
    for f in range(folds):
        hits, prims = [], []
        for k in kinds:
            mine = np.ones(len(samples), bool) if k is None else samples.primitive == k
            test = np.flatnonzero((fold_of == f) & mine)
            train = np.flatnonzero((fold_of != f) & mine)
            if len(test) == 0:
                continue
            det = GoalDetector(features, seed=seed, **detector_options)
            det.fit([a[train] for a in samples.arrays], samples.label[train])
            hits.append(det.predict([a[test] for a in samples.arrays]) == samples.label[test])
            prims.append(samples.primitive[test])
        if not hits:
            continue
        hit, prim = np.concatenate(hits), np.concatenate(prims)
        accs.append(float(hit.mean()))
        for k in np.unique(prim):
            per.setdefault(int(k), []).append(float(hit[prim == k].mean()))
    return CrossValidation(
        features,
        float(np.mean(accs)),
        float(np.std(accs)),
        accs,
        {k: (float(np.mean(v)), float(np.std(v))) for k, v in per.items()},
        len(samples),
        per_primitive,
    )


def _fold_assignment(samples: GoalSamples, folds: int, seed: int) -> NDArray[np.int64]:
    """Each changepoint's pair of samples goes to one fold; pairs are dealt round-robin within
    each primitive after a seeded shuffle, so every fold sees every primitive."""
    rng = np.random.default_rng(seed)
    keys = samples.pair()
    pairs, first = np.unique(keys, return_index=True)
    prim = samples.primitive[first]
    fold_of_pair = np.empty(len(pairs), dtype=np.int64)
    offset = 0
    for k in np.unique(prim):
        idx = rng.permutation(np.flatnonzero(prim == k))
        fold_of_pair[idx] = (np.arange(len(idx)) + offset) % folds
        offset += len(idx)
    return fold_of_pair[np.searchsorted(pairs, keys)]
