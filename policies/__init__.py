"""Scripted baselines, stable-baselines3 training and evaluation (``manigraph.policies``).

Installed as ``manigraph.policies``, never as a top-level ``policies``.
"""
