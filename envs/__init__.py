"""MuJoCo tasks, simulated haptic sensors and Gymnasium environments (``manigraph.envs``).

The tasks (grasp, unscrew, peg-in-hole with grooves) arrive with the MuJoCo task suite; this
package is installed as ``manigraph.envs``, never as a top-level ``envs``.
"""
