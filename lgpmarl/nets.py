"""The dueling Q-network shared by all agents (three conv layers, three FC layers, two heads)."""

from __future__ import annotations

import torch
from torch import nn

from lgpmarl.config import ModelConfig


class DuelingQNet(nn.Module):
    """Q(s, .) = V(s) + A(s, .) - mean A(s, .) from (..., C, H, W) observations.

    ``cfg`` gives the layer sizes (``config.ModelConfig``: conv layers (out, kernel, stride) with
    no padding, fully connected widths, head width); the input and output sizes come from the
    renderer and the action spec.
    """

    def __init__(self, in_shape: tuple[int, int, int], n_actions: int, cfg: ModelConfig):
        super().__init__()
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
