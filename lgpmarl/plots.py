"""Figures: the fleet's paths over the field with the model's mean and uncertainty."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402


def _masked(x: torch.Tensor, nav: torch.Tensor) -> np.ma.MaskedArray:
    return np.ma.masked_where(~nav.cpu().numpy(), x.detach().cpu().float().numpy())


def vehicle_label(vehicle: int) -> str:
    """A vehicle's name in every output: its id in the fleet's log, which is its agent index (0..N-1) in a mission."""
    return f"vehicle {vehicle}"


def mission_figure(field: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, paths: torch.Tensor,
                   nav: torch.Tensor, title: str = "") -> plt.Figure:
    """Ground truth with the paths (T, N, 2), model mean and model sigma of one mission, each with its colour bar."""
    fig, axes = _map_panels(3, (10, 4.4))
    paths = paths.detach().cpu().numpy()
    panels = (("ground truth + paths (o: start)", field, "field (normalised)"),
              ("model mean", mu, "model mean mu (normalised)"),
              ("model uncertainty", sigma, "model std sigma (normalised)"))
    for ax, (name, img, unit) in zip(axes, panels, strict=True):
        im = ax.imshow(_masked(img, nav), cmap="viridis", vmin=0, vmax=1)
        ax.set_title(name, fontsize=9)
        _cells_axes(ax, ylabel=ax is axes[0])
        fig.colorbar(im, ax=ax, shrink=0.8, pad=0.02).set_label(unit, fontsize=8)
    for i in range(paths.shape[1]):
        axes[0].plot(paths[:, i, 1], paths[:, i, 0], "-", lw=1.5, color=f"C{i + 1}", label=vehicle_label(i))
        axes[0].plot(paths[0, i, 1], paths[0, i, 0], "o", ms=4, color=f"C{i + 1}")
    _vehicle_legend(fig, axes[0])
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def error_vs_distance(results, path, max_steps: int, metric: str = "nsor", title: str = "",
                      cell_m: float | None = None, step: int = 2) -> None:
    """Mean error against the fraction of the distance budget, with the interquartile band per planner.

    Quartiles, not mean +- std: a few missions where a model diverges (EG-PSO's global GP can end
    above nSoR 2) would otherwise stretch every band over the whole axis.
    """
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, r in enumerate(results):
        m = r.metrics[metric]
        x = np.arange(m.shape[1]) / max_steps * 100
        lo, hi = np.percentile(m, [25, 75], axis=0)
        ax.plot(x, m.mean(0), label=f"{r.label} (mean, IQR band)", color=f"C{i}")
        ax.fill_between(x, lo, hi, color=f"C{i}", alpha=0.15)
    if title:
        ax.set_title(title, fontsize=9)
    ax.set_xlabel("distance budget spent (%)")
    if cell_m is not None:  # a step is a move of ``step`` cells: the budget in km on top
        km = step * max_steps * cell_m / 1000 / 100
        top = ax.secondary_xaxis("top", functions=(lambda p: p * km, lambda d: d / km))
        top.set_xlabel(f"nominal distance per vehicle (km, {step} cells per step)", fontsize=8)
    ax.set_ylabel("nSoR" if metric == "nsor" else metric)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def final_error_boxes(results, path, metric: str = "nsor", title: str = "") -> None:
    """Box plots of the final error; the axis stops at the largest 99th percentile, outliers above are counted."""
    fig, ax = plt.subplots(figsize=(1.6 * len(results) + 2, 4))
    finals = [r.metrics[metric][:, -1] for r in results]
    ax.boxplot(finals, showfliers=True)
    if title:
        ax.set_title(title, fontsize=9)
    top = 1.1 * max(np.percentile(f, 99) for f in finals)
    ax.set_ylim(bottom=0, top=top)
    for j, f in enumerate(finals, start=1):
        above = int((f > top).sum())
        if above:
            ax.annotate(f"{above} above", (j, top), ha="center", va="top", fontsize=8)
    ax.set_xticks(range(1, len(results) + 1), [r.label for r in results], rotation=20)
    ax.set_ylabel("final nSoR" if metric == "nsor" else metric)
    ax.grid(alpha=0.3, axis="y")
    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)


def _map_panels(n: int, figsize: tuple[float, float]):
    """A row of ``n`` map panels on one grid (shared axes), laid out so titles, labels and colour bars never overlap."""
    fig, axes = plt.subplots(1, n, figsize=figsize, squeeze=False, layout="constrained", sharex=True, sharey=True)
    fig.get_layout_engine().set(h_pad=0.1, w_pad=0.06)  # inches: room between the suptitle and the panel titles
    return fig, axes[0]


def _cells_axes(ax, ylabel: bool = True) -> None:
    """Label a map panel's axes in cells (rows grow southwards); ``ylabel=False`` for a panel beside another."""
    ax.set_xlabel("column (cell)", fontsize=8)
    if ylabel:
        ax.set_ylabel("row (cell)", fontsize=8)
    ax.tick_params(labelsize=7)


def _vehicle_legend(fig: plt.Figure, ax) -> None:
    """The vehicles' legend below the panels (on a map it would hide water), one entry per vehicle."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 6), fontsize=8, frameon=False)


def paths_per_planner(results, lake, path, title: str = "") -> None:
    """The first mission's paths of every planner over the (shared) ground truth."""
    fig, axes = _map_panels(len(results), (3 * len(results) + 1.5, 4.6))
    for ax, r in zip(axes, results, strict=True):
        ex = r.example
        im = ax.imshow(_masked(ex["field"], lake.nav), cmap="viridis", vmin=0, vmax=1)
        p = ex["paths"].numpy()
        for i in range(p.shape[1]):
            ax.plot(p[:, i, 1], p[:, i, 0], "-", lw=1.5, color=f"C{i + 1}", label=vehicle_label(i))
            ax.plot(p[0, i, 1], p[0, i, 0], "o", ms=4, color=f"C{i + 1}")
        ax.set_title(r.label, fontsize=9)
        _cells_axes(ax, ylabel=ax is axes[0])
    _vehicle_legend(fig, axes[0])
    fig.colorbar(im, ax=axes, shrink=0.8, pad=0.02, label="field (normalised)")
    fig.suptitle(f"paths of mission 1 (o: start){': ' + title if title else ''}", fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def local_gp_panels(example: dict, lake, path, title: str = "") -> None:
    """The local GPs' zones over the ground truth, and the fused mean and sigma of one mission."""
    from matplotlib.lines import Line2D

    from lgpmarl.gp import to_map
    from lgpmarl.gp.local import OFFSET_M, SPACING_M, centroid_grid, lake_radius

    fig, axes = _map_panels(3, (10, 4.6))
    mu = to_map(lake, example["mu"][None].to(lake.device))[0]
    sigma = to_map(lake, example["sigma"][None].to(lake.device))[0]
    panels = ((f"local GP zones ({example['label']})", example["field"], "field (normalised)"),
              ("fused mean", mu, "fused mean mu (normalised)"),
              ("fused uncertainty", sigma, "fused std sigma (normalised)"))
    for ax, (name, img, unit) in zip(axes, panels, strict=True):
        im = ax.imshow(_masked(img, lake.nav), cmap="viridis", vmin=0, vmax=1)
        ax.set_title(name, fontsize=9)
        _cells_axes(ax, ylabel=ax is axes[0])
        fig.colorbar(im, ax=ax, shrink=0.8, pad=0.02).set_label(unit, fontsize=8)
    if "centroids" in example:  # the local GPs the mission flew
        centroids, reach = example["centroids"], example["radius"]
    else:  # the paper's lattice
        spacing, offset, reach = lake.whole_cells(SPACING_M), lake.whole_cells(OFFSET_M, 0), lake_radius(lake)
        centroids = centroid_grid(lake.to("cpu"), spacing, offset)
    for c in centroids.numpy():
        axes[0].add_patch(plt.Circle((c[1], c[0]), reach, fill=False, color="w", lw=0.8))
        axes[0].plot(c[1], c[0], "+", color="w", ms=4)
    h, w = lake.shape
    axes[0].set(xlim=(-0.5, w - 0.5), ylim=(h - 0.5, -0.5))  # the map, not the circles, sets the (shared) extent
    zone = [Line2D([], [], color="k", marker="o", ms=8, mfc="none", ls="none"),
            Line2D([], [], color="k", marker="+", ls="none")]
    fig.legend(zone, ["a local GP's reach (on the first map)", "its centroid"], loc="outside lower center",
               ncols=2, fontsize=8, frameon=False)
    fig.suptitle(f"the model at the end of mission 1{': ' + title if title else ''}", fontsize=10)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plan_figure(mu: torch.Tensor, sigma: torch.Tensor, nav: torch.Tensor, cells: torch.Tensor, planned: torch.Tensor,
                vehicles: list, path, title: str = "") -> None:
    """The planner's view: the fused mean and sigma maps, each vehicle's logged path (T, N, 2) and its planned cells (K, N, 2)."""
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 4.6), layout="constrained")
    fig.get_layout_engine().set(h_pad=0.1, w_pad=0.06)
    cells, planned = cells.cpu().numpy(), planned.cpu().numpy()
    for ax, img, name, unit in zip(axes, (mu, sigma), ("model mean", "model uncertainty"),
                                   ("mean (normalised field value)", "std (normalised field value)"), strict=True):
        im = ax.imshow(_masked(img, nav), cmap="viridis", vmin=0, vmax=1)
        for i, vid in enumerate(vehicles):
            colour = f"C{i + 1}"
            ax.plot(cells[:, i, 1], cells[:, i, 0], "-", lw=1.2, color=colour, label=vehicle_label(vid))
            ahead = np.concatenate((cells[-1:, i], planned[:, i]))
            ax.plot(ahead[:, 1], ahead[:, 0], "--", lw=2.5, color="w")
            ax.plot(ahead[:, 1], ahead[:, 0], "--", lw=1.5, color=colour)
            ax.plot(cells[-1, i, 1], cells[-1, i, 0], "o", ms=5, color=colour)
            ax.plot(planned[-1, i, 1], planned[-1, i, 0], "x", ms=6, mew=2, color=colour)
        ax.set_title(name, fontsize=9)
        _cells_axes(ax)
        fig.colorbar(im, ax=ax, shrink=0.75, pad=0.02, label=unit)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"plan (solid: logged, o: now, dashed to x: planned){': ' + title if title else ''}", fontsize=9)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def mission_animation(results, lake, path, title: str = "", fps: int = 6) -> None:
    """GIF of mission 1 for every planner: the paths growing over the model's mean and uncertainty, step by step."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    from lgpmarl.gp import to_map

    n_cols = len(results)
    fig, axes = plt.subplots(2, n_cols, figsize=(2.9 * n_cols + 1.2, 7.0), squeeze=False, layout="constrained")
    frames = [(to_map(lake, r.example["mu_steps"].to(lake.device)).cpu(),
               to_map(lake, r.example["sigma_steps"].to(lake.device)).cpu(), r.example["paths"].numpy()) for r in results]
    images, lines, heads = [], [], []
    for col, (r, (mu, sigma, p)) in enumerate(zip(results, frames, strict=True)):
        for row, (maps, name) in enumerate(((mu, "model mean"), (sigma, "model uncertainty"))):
            ax = axes[row, col]
            images.append((ax.imshow(_masked(maps[0], lake.nav), cmap="viridis", vmin=0, vmax=1), maps))
            for i in range(p.shape[1]):
                lines.append((ax.plot([], [], "-", lw=1.5, color=f"C{i + 1}", label=vehicle_label(i))[0], p[:, i]))
                heads.append((ax.plot([], [], "o", ms=4, color=f"C{i + 1}")[0], p[:, i]))
            ax.set_title(f"{r.label}: {name}", fontsize=9)
            _cells_axes(ax)
    fig.colorbar(images[0][0], ax=axes, shrink=0.6, label="normalised field value (mean) / std")
    axes[0, 0].legend(fontsize=6, loc="lower left")
    steps = frames[0][2].shape[0]
    caption = fig.suptitle("", fontsize=9)

    def draw(t: int):
        for im, maps in images:
            im.set_data(_masked(maps[t], lake.nav))
        for line, p in lines:
            line.set_data(p[: t + 1, 1], p[: t + 1, 0])
        for head, p in heads:
            head.set_data(p[t : t + 1, 1], p[t : t + 1, 0])
        caption.set_text(f"mission 1, step {t} of {steps - 1}{': ' + title if title else ''}")
        return []

    FuncAnimation(fig, draw, frames=steps, interval=1000 // fps).save(path, writer=PillowWriter(fps=fps), dpi=70)
    plt.close(fig)
