"""Online field models: batched local GPs (the method) and a global GP (PSO baseline, comparison)."""

from lgpmarl.gp.core import KernelConfig
from lgpmarl.gp.global_ import GLOBAL_KERNEL, GlobalGP, global_kernel
from lgpmarl.gp.local import LocalGPs, to_map

__all__ = ["KernelConfig", "LocalGPs", "GlobalGP", "GLOBAL_KERNEL", "global_kernel", "to_map"]
