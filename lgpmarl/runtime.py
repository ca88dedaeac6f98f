"""What a run does with its config at start-up: threads, device, and the config of a resumed run.

``lgpmarl.config`` holds the schemas; these helpers act on the process (torch threads and devices)
or merge a checkpoint's saved config with a command line.
"""

from __future__ import annotations

from omegaconf import DictConfig, OmegaConf

from lgpmarl.config import ConfigError, TrainConfig


def apply_threads(threads: int) -> None:
    """Set this process's CPU threads (0 keeps torch's default of one per core).

    Two processes that each take every core do not share the machine, they stall each other: a
    second run beside a training run made its learning step 25x slower on 2 cores. Runs started by
    hand on one machine should split the cores (``threads=1`` each on 2 cores); Hydra's joblib
    launcher already limits its workers.
    """
    if threads:
        import torch

        torch.set_num_threads(threads)


def resolve_device(name: str):
    """'auto' -> cuda when available, else cpu; a CUDA device on a machine without one is an error."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"config key 'device' = {name!r}: CUDA is not available here")
    return torch.device(name)


#: Keys a resumed run may change: its length, its session limit, logging and where it runs.
RESUMABLE = ("experiment.episodes", "experiment.stop_after", "experiment.eval_every", "experiment.eval_episodes",
             "logger", "device", "threads", "save_buffer", "buffer_every")


def resumed_config(saved: dict, overrides: list[str]) -> DictConfig:
    """The saved run's config with the command line's key overrides applied on top.

    ``python train.py resume=<run dir>`` continues with the run's own settings; key overrides such
    as ``experiment.episodes=20000`` extend or adjust it. Switching a group (``reward=sigma``) would
    make a different run, so it is refused.
    """
    cfg = OmegaConf.merge(OmegaConf.structured(TrainConfig), saved)
    cfg.experiment.stop_after = None  # a session limit belongs to the session that set it
    for item in overrides:
        key = item.split("=", 1)[0].lstrip("+~")
        if key == "resume":
            continue
        if not any(key == k or key.startswith(k + ".") for k in RESUMABLE):
            raise ConfigError(f"config key '{key}' cannot be changed when resuming a run "
                              f"(only {', '.join(RESUMABLE)}): it would make a different experiment")
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist([item.lstrip("+")]))
    return cfg
