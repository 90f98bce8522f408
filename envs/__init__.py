"""MuJoCo tasks, simulated haptic sensors and Gymnasium environments (``manigraph.envs``).

Importing this package registers the environments (ids under ``manigraph/``)::

    manigraph/Grasp-v0          manigraph/GraspRecovery-v0       manigraph/GraspRetry-v0
    manigraph/Unscrew-v0        manigraph/UnscrewRecovery-v0     manigraph/UnscrewRetry-v0
    manigraph/PegInHole-v0      manigraph/PegInHoleRecovery-v0   manigraph/PegInHoleRetry-v0

(the peg-in-hole family takes ``groove="straight" | "square" | "curved"``).

Installed as ``manigraph.envs``, never as a top-level ``envs``.
"""

from manigraph.envs.registration import ENV_IDS, register_envs

register_envs()


def __getattr__(name: str):
    # The environment classes import gymnasium and MuJoCo models lazily.
    if name == "ActionError":
        from manigraph.envs.oracle_env import ActionError

        return ActionError
    if name == "OracleVecEnv":
        from manigraph.envs.vector import OracleVecEnv

        return OracleVecEnv
    raise AttributeError(f"module 'manigraph.envs' has no attribute {name!r}")


__all__ = ["ENV_IDS", "register_envs", "ActionError", "OracleVecEnv"]
