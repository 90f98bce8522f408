"""manigraph: manipulation graphs from multimodal haptic demonstrations.

The numerics live in the Rust core (``manigraph._core``); this package re-exports them with the
Python-side helpers. Every error manigraph raises for bad input is a :class:`ManigraphError`,
itself a ``ValueError``.
"""

from manigraph._core import (
    Bocpd,
    BocpdStep,
    ConfigError,
    EmptyInputError,
    GraphFileError,
    InternalError,
    InvalidParameterError,
    ManigraphError,
    ManipulationGraph,
    ModeDetector,
    ModeVerdict,
    NiwPrior,
    NonFiniteError,
    NormalGammaPrior,
    NotPositiveDefiniteError,
    Segmentation,
    ShapeError,
    SkillGraph,
    SpectralResult,
    Standardizer,
    __version__,
    segments_from_changepoints,
    spectral_clustering,
)
from manigraph.cluster import SpectralClustering
from manigraph.graphs import load_graph, to_networkx
from manigraph.segmentation import (
    ModalityPrior,
    SegmentationConfig,
    SegmentationResult,
    score_events,
    segment,
)

__all__ = [
    "Bocpd",
    "BocpdStep",
    "ConfigError",
    "EmptyInputError",
    "GraphFileError",
    "InternalError",
    "InvalidParameterError",
    "ManigraphError",
    "ManipulationGraph",
    "ModalityPrior",
    "ModeDetector",
    "ModeVerdict",
    "NiwPrior",
    "NonFiniteError",
    "NormalGammaPrior",
    "NotPositiveDefiniteError",
    "Segmentation",
    "SegmentationConfig",
    "SegmentationResult",
    "ShapeError",
    "SkillGraph",
    "SpectralClustering",
    "SpectralResult",
    "Standardizer",
    "__version__",
    "load_graph",
    "score_events",
    "segment",
    "segments_from_changepoints",
    "spectral_clustering",
    "to_networkx",
]
