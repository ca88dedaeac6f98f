"""Figures: the fleet's paths over the field with the model's mean and uncertainty."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402


def _masked(x: torch.Tensor, nav: torch.Tensor) -> np.ma.MaskedArray:
    return np.ma.masked_where(~nav.cpu().numpy(), x.detach().cpu().float().numpy())


def mission_figure(field: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, paths: torch.Tensor,
                   nav: torch.Tensor, title: str = "") -> plt.Figure:
    """Ground truth with the paths (T, N, 2), model mean and model sigma of one mission."""
    fig, axes = plt.subplots(1, 3, figsize=(9, 4.2))
    paths = paths.detach().cpu().numpy()
    for ax, img, name in zip(axes, (field, mu, sigma), ("ground truth + paths", "model mean", "model sigma"),
                             strict=True):
        im = ax.imshow(_masked(img, nav), cmap="viridis", vmin=0, vmax=1)
        ax.set_title(name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    for i in range(paths.shape[1]):
        axes[0].plot(paths[:, i, 1], paths[:, i, 0], "-", lw=1.5, color=f"C{i + 1}")
        axes[0].plot(paths[0, i, 1], paths[0, i, 0], "o", ms=4, color=f"C{i + 1}")
    fig.colorbar(im, ax=axes, shrink=0.7)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig
