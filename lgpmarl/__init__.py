"""lgpmarl: batched multi-agent informative path planning with local Gaussian processes."""

from lgpmarl.allocator import keep_large_blocks

keep_large_blocks()  # before any tensor is made: every entry point imports the package first

from lgpmarl.build import make_env  # noqa: E402
from lgpmarl.env import IPPEnv  # noqa: E402

__all__ = ["IPPEnv", "make_env", "keep_large_blocks"]
