"""manigraph's configuration files (``manigraph.configs``): segmentation defaults and the
per-algorithm reinforcement-learning hyperparameters under ``rl/``, installed with the package."""
