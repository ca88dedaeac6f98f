"""lgpmarl: batched multi-agent informative path planning with local Gaussian processes."""

from lgpmarl.env import IPPEnv, make_env

__all__ = ["IPPEnv", "make_env"]
