#!/usr/bin/env bash
# Relearns the manipulation graphs bundled with the package (rust/python/manigraph/data/graphs),
# one `manigraph graph TASK --quick` run per task, seed 0. Run it after a change to mode
# discovery, the detectors or the graph file's schema; it takes a few minutes per task.
# Usage: bash scripts/bundle_graphs.sh [TASK ...]   (default: every task)
set -euo pipefail
cd "$(dirname "$0")/.."
out="rust/python/manigraph/data/graphs"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
tasks=("$@")
[ ${#tasks[@]} -eq 0 ] && tasks=(peg-straight peg-square peg-curved grasp unscrew)
for task in "${tasks[@]}"; do
    python3 -m manigraph graph "$task" --quick --out "$work/$task"
    cp "$work/$task/graph.json" "$out/$task.json"
done
