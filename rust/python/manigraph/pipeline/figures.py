"""The run folder's figures: segment clusters and the skill graph (000 Fig. 6), the modes'
similarity heat map (000 Fig. 7), the manipulation graph (000 Fig. 9), detection and success
rates (000 Fig. 10), and goal detection per primitive (001 Fig. 9). The segmentation figure
(001 Fig. 5) is :func:`manigraph.plotting.plot_segmentation`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from manigraph.io import atomic_path


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    _plt().close(fig)


def _circle(n: int) -> np.ndarray:
    a = np.linspace(np.pi / 2, np.pi / 2 - 2 * np.pi, n, endpoint=False)
    return np.stack([np.cos(a), np.sin(a)], axis=1)


def _draw_graph(ax, labels, edges, colors, title):
    pos = _circle(len(labels))
    for a, b, p in edges:
        ax.annotate(
            "",
            xy=pos[b],
            xytext=pos[a],
            arrowprops={
                "arrowstyle": "-|>",
                "lw": 0.8 + 2.5 * p,
                "color": "0.35",
                "shrinkA": 16,
                "shrinkB": 16,
                "connectionstyle": "arc3,rad=0.15",
            },
        )
        mid = (pos[a] + pos[b]) / 2
        ax.text(mid[0], mid[1], f"{p:.2f}", fontsize=7, color="0.3", ha="center")
    for (x, y), lab, c in zip(pos, labels, colors, strict=True):
        ax.scatter([x], [y], s=900, color=c, edgecolor="k", zorder=3)
        ax.text(x, y, lab, ha="center", va="center", fontsize=8, zorder=4)
    ax.set_xlim(-1.5, 1.5)
    ax.set_ylim(-1.5, 1.5)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title)


def plot_skill_graph(path: Path, graph, table) -> None:
    """Segment end positions coloured by skill, and the graph with transition probabilities."""
    plt = _plt()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(11, 4.8))
    assign = np.array([-1 if a is None else a for a in graph.assignments])
    cmap = plt.get_cmap("tab10")
    pos = table.final_pose
    for s in range(graph.num_skills):
        m = assign == s
        a0.scatter(pos[m, 0] * 100, pos[m, 2] * 100, color=cmap(s % 10), label=f"skill {s}", s=30)
    m = assign < 0
    if m.any():
        a0.scatter(pos[m, 0] * 100, pos[m, 2] * 100, marker="x", color="0.5", label="removed")
    a0.set_xlabel("x (cm)")
    a0.set_ylabel("z (cm)")
    a0.set_title("segment end poses, clustered into skills")
    a0.legend(fontsize=7)
    edges = [(e["from"], e["to"], e["probability"]) for e in graph.edges]
    labels = [f"S{s}\n({n['support']})" for s, n in enumerate(graph.nodes)]
    _draw_graph(
        a1,
        labels,
        edges,
        [cmap(s % 10) for s in range(graph.num_skills)],
        f"skill graph of {graph.task}: {graph.num_skills} skills",
    )
    _save(fig, path)


def plot_similarity(path: Path, features: np.ndarray, labels: np.ndarray, names) -> None:
    """The explorations' affinity matrix ordered by mode, with the mode blocks marked."""
    plt = _plt()
    z = (features - features.mean(0)) / (features.std(0) + 1e-12)
    d2 = ((z[:, None, :] - z[None, :, :]) ** 2).sum(-1)
    sigma = 0.2 * np.median(np.sqrt(d2[np.triu_indices(len(z), 1)])) + 1e-12
    k = np.exp(-d2 / (2 * sigma * sigma))
    order = np.argsort(labels, kind="stable")
    fig, ax = plt.subplots(figsize=(6.2, 5.4))
    im = ax.imshow(k[np.ix_(order, order)], cmap="viridis", vmin=0, vmax=1)
    bounds = np.flatnonzero(np.diff(labels[order])) + 0.5
    for b in bounds:
        ax.axhline(b, color="w", lw=0.8)
        ax.axvline(b, color="w", lw=0.8)
    starts = np.concatenate([[0], np.ceil(bounds).astype(int)])
    for s, m in zip(starts, labels[order][starts], strict=True):
        ax.text(s, -1, names.get(int(m), str(m)), fontsize=6, rotation=60, ha="left", va="bottom")
    fig.colorbar(im, ax=ax, label="affinity")
    ax.set_xlabel("exploration (ordered by mode)")
    ax.set_ylabel("exploration")
    _save(fig, path)


def plot_manipulation_graph(path: Path, graph) -> None:
    """Skills (circles) with their success mode, and the failure modes they reach (red)."""
    plt = _plt()
    sg = graph.skill_graph
    fig, ax = plt.subplots(figsize=(7.5, 6))
    edges = [(e["from"], e["to"], e["probability"]) for e in sg.edges]
    labels = [f"S{s}\nM{graph.success_mode(s)}" for s in range(sg.num_skills)]
    colors = ["#9bd39b" if s != graph.goal_skill else "#ffd27f" for s in range(sg.num_skills)]
    _draw_graph(
        ax,
        labels,
        edges,
        colors,
        f"manipulation graph of {graph.task}: {graph.num_modes} modes (goal: yellow)",
    )
    pos = _circle(sg.num_skills)
    for s in range(sg.num_skills):
        fails = graph.failure_modes(s)
        for i, m in enumerate(fails):
            p = pos[s] * (1.38 + 0.0 * i) + np.array([0.22 * (i - (len(fails) - 1) / 2), 0])
            ax.annotate(
                "",
                xy=p,
                xytext=pos[s],
                arrowprops={"arrowstyle": "-|>", "color": "r", "shrinkA": 16, "shrinkB": 8},
            )
            ax.text(
                p[0],
                p[1],
                f"M{m}",
                color="w",
                fontsize=7,
                ha="center",
                va="center",
                bbox={"boxstyle": "round", "fc": "#d9534f", "ec": "none"},
            )
    _save(fig, path)


def plot_rates(path: Path, policies: dict, modes: list[dict], events: list[dict]) -> None:
    """Success rates per policy (95% intervals), mode detection and event segmentation rates."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    names = list(policies)
    for i, cond in enumerate(("nominal", "perturbed")):
        rates = [policies[n][cond]["success_rate"] for n in names]
        lo = [r - policies[n][cond]["ci95"][0] for n, r in zip(names, rates, strict=True)]
        hi = [policies[n][cond]["ci95"][1] - r for n, r in zip(names, rates, strict=True)]
        x = np.arange(len(names)) + (i - 0.5) * 0.38
        axes[0].bar(x, rates, 0.36, yerr=[lo, hi], capsize=3, label=cond)
    axes[0].set_xticks(np.arange(len(names)), names)
    axes[0].set_ylim(0, 1.05)
    axes[0].set_ylabel("task success (ground truth)")
    axes[0].set_title("policies, with 95% intervals")
    axes[0].legend(fontsize=8)
    det = [m["detection_rate"] if m["detection_rate"] is not None else 0 for m in modes]
    colors = ["#5cb85c" if m["kind"] == "success" else "#d9534f" for m in modes]
    x = np.arange(len(modes))
    with_templates = any(m.get("template_detection_rate") is not None for m in modes)
    width = 0.4 if with_templates else 0.8
    at = x - width / 2 * with_templates
    axes[1].bar(at, det, width, color=colors, label="spectral (graph traversal)")
    for key, marker, size, label in (
        ("detection_rate_all_modes", "k_", 12, "spectral, among all modes"),
        ("outcome_rate", "kx", 7, "spectral, outcome right"),
    ):
        values = [m.get(key) for m in modes]
        if any(v is not None for v in values):
            axes[1].plot(
                at,
                [np.nan if v is None else v for v in values],
                marker,
                markersize=size,
                markeredgewidth=2,
                label=label,
            )
    if with_templates:
        tem = [m.get("template_detection_rate") or 0 for m in modes]
        axes[1].bar(
            x + width / 2, tem, width, color=colors, alpha=0.45, hatch="//", label="templates"
        )
    axes[1].legend(fontsize=8)
    axes[1].set_xticks(x, [f"M{m['id']}" for m in modes])
    axes[1].set_ylim(0, 1.05)
    axes[1].set_title("mode detection (green: success, red: failure modes)")
    axes[2].bar([e["name"] for e in events], [e["success_rate"] for e in events], color="#337ab7")
    axes[2].set_ylim(0, 1.05)
    axes[2].set_title("events segmented (joint BOCPD)")
    axes[2].tick_params(axis="x", rotation=30)
    _save(fig, path)


def plot_goal_detection(path: Path, goals: dict, task: str) -> None:
    """Cross-validated goal-detection accuracy per primitive, ST-HMP beside HMP, with the
    spread over folds (001 Fig. 9) and the paper's range shaded."""
    plt = _plt()
    st, hmp = goals["st_hmp"], goals["hmp"]
    hmp_of = {p["primitive"]: p for p in hmp["by_primitive"]}
    prims = [p for p in st["by_primitive"] if p["primitive"] >= 0]
    names = [
        f"skill {p['primitive']}\n{goals['primitive_events'].get(str(p['primitive']), '')}"
        for p in prims
    ] + ["all"]
    fig, ax = plt.subplots(figsize=(1.6 * len(names) + 2, 3.8))
    ax.axhspan(0.775, 1.0, color="0.9", zorder=0, label="paper (77.5%-100%)")
    x = np.arange(len(names))
    for i, (label, rows, total) in enumerate(
        (("ST-HMP", prims, st), ("HMP", [hmp_of.get(p["primitive"]) for p in prims], hmp))
    ):
        acc = [r["accuracy"] if r else 0.0 for r in rows] + [total["accuracy"]]
        sd = [r["accuracy_sd"] if r else 0.0 for r in rows] + [total["accuracy_sd"]]
        ax.bar(x + (i - 0.5) * 0.38, acc, 0.36, yerr=sd, capsize=3, label=label, zorder=2)
    ax.set_xticks(x, names, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("accuracy (5-fold)")
    ax.set_title(f"{task}: goal detection, {goals['samples']} windows")
    ax.legend(fontsize=8, loc="lower right")
    _save(fig, path)
