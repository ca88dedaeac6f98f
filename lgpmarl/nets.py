"""The dueling Q-network shared by all agents (three conv layers, three FC layers, two heads)."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn


@dataclass(frozen=True)
class NetConfig:
    """Sizes of the dueling CNN. Conv layers are (out_channels, kernel, stride), no padding."""

    convs: tuple[tuple[int, int, int], ...] = ((16, 4, 4), (32, 3, 2), (32, 3, 1))
    hidden: tuple[int, ...] = (256, 256, 256)
    head: int = 64

    def __post_init__(self) -> None:
        if not self.convs or not self.hidden:
            raise ValueError("the Q-network needs at least one conv and one hidden layer")
        if any(min(c) < 1 for c in self.convs) or min(self.hidden) < 1 or self.head < 1:
            raise ValueError(f"all layer sizes must be >= 1, got {self}")


#: The public implementation's sizes: 13.6 M weights in the first linear layer.
PAPER_NET = NetConfig(convs=((64, 3, 1), (32, 3, 1), (16, 3, 1)), hidden=(512, 256, 256, 256), head=64)


class DuelingQNet(nn.Module):
    """Q(s, .) = V(s) + A(s, .) - mean A(s, .) from (..., C, H, W) observations."""

    def __init__(self, in_shape: tuple[int, int, int], n_actions: int, cfg: NetConfig | None = None):
        super().__init__()
        cfg = cfg or NetConfig()
        layers: list[nn.Module] = []
        channels = in_shape[0]
        for out, kernel, stride in cfg.convs:
            layers += [nn.Conv2d(channels, out, kernel, stride), nn.ReLU()]
            channels = out
        self.encoder = nn.Sequential(*layers, nn.Flatten())
        try:
            with torch.no_grad():
                flat = self.encoder(torch.zeros(1, *in_shape)).shape[-1]
        except RuntimeError as err:
            raise ValueError(f"model.convs {list(cfg.convs)} do not fit observations of shape {tuple(in_shape)}: "
                             f"{err}") from None
        fc: list[nn.Module] = []
        for width in cfg.hidden:
            fc += [nn.Linear(flat, width), nn.ReLU()]
            flat = width
        self.body = nn.Sequential(*fc)
        self.value = nn.Sequential(nn.Linear(flat, cfg.head), nn.ReLU(), nn.Linear(cfg.head, 1))
        self.advantage = nn.Sequential(nn.Linear(flat, cfg.head), nn.ReLU(), nn.Linear(cfg.head, n_actions))
        self.in_shape = tuple(in_shape)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        lead = obs.shape[:-3]
        if tuple(obs.shape[-3:]) != self.in_shape:
            raise ValueError(f"expected observations (..., {self.in_shape}), got {tuple(obs.shape)}")
        x = obs.reshape(-1, *self.in_shape)
        if x.device.type == "cpu":  # oneDNN's convolutions run ~15 % faster on channels-last inputs
            x = x.contiguous(memory_format=torch.channels_last)
        z = self.body(self.encoder(x))
        adv = self.advantage(z)
        q = self.value(z) + adv - adv.mean(-1, keepdim=True)
        return q.reshape(*lead, -1)
