from prior_common.env.locomotion_env import LocomotionEnv

__all__ = ["LocomotionEnv"]
