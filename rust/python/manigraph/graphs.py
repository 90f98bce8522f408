"""Loading graph files of any kind, and networkx export.

Graph files are versioned JSON (see ``manigraph_core::graph::document``): a file from a newer
schema, of another kind, truncated or inconsistent raises :class:`manigraph.GraphFileError`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from manigraph._core import (
    GraphFileError,
    ManipulationGraph,
    ModeDetector,
    SkillGraph,
    graph_file_kind,
)

_LOADERS = {
    "skill_graph": SkillGraph.load,
    "manipulation_graph": ManipulationGraph.load,
    "mode_detector": ModeDetector.load,
}


def load_graph(path: str | Path) -> SkillGraph | ManipulationGraph | ModeDetector:
    """Loads whichever object a graph file holds."""
    kind, _task = graph_file_kind(Path(path))
    try:
        return _LOADERS[kind](Path(path))
    except KeyError:  # pragma: no cover - the core only writes known kinds
        raise GraphFileError(f"{path}: unknown kind {kind!r}") from None


def to_networkx(graph: SkillGraph | ManipulationGraph) -> Any:
    """A ``networkx.DiGraph``: skills as nodes (with their attributes), transitions as edges
    with ``probability`` and ``count``; for a manipulation graph each skill also carries its
    ``success_mode`` and ``failure_modes``, and the graph its ``modes`` and ``goal_skill``."""
    import networkx as nx

    skills = graph.skill_graph if isinstance(graph, ManipulationGraph) else graph
    g = nx.DiGraph(task=skills.task)
    for node in skills.nodes:
        g.add_node(node["id"], **{k: v for k, v in node.items() if k != "id"})
    for e in skills.edges:
        g.add_edge(e["from"], e["to"], probability=e["probability"], count=e["count"])
    if isinstance(graph, ManipulationGraph):
        g.graph["modes"] = graph.modes
        g.graph["goal_skill"] = graph.goal_skill
        for s in g.nodes:
            g.nodes[s]["success_mode"] = graph.success_mode(s)
            g.nodes[s]["failure_modes"] = graph.failure_modes(s)
    return g
