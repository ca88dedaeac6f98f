"""The map figures: labelled axes and colour bars, vehicles named as in the logs, no text over other text."""

from __future__ import annotations

from itertools import combinations
from types import SimpleNamespace

import pytest
import torch

from lgpmarl import planning, plots
from lgpmarl.gp import to_map


@pytest.fixture
def mission(lake):
    """A random field, model and three vehicles' paths (T, N, 2) on the shipped lake."""
    g = torch.Generator().manual_seed(0)
    h, w = lake.shape
    water = lake.water.cpu()
    paths = torch.stack([water[torch.randint(0, len(water), (3,), generator=g)] for _ in range(6)])
    return {"field": torch.rand(h, w, generator=g), "mu": torch.rand(lake.n_water, generator=g),
            "sigma": torch.rand(lake.n_water, generator=g), "paths": paths, "label": "LMPP"}


@pytest.fixture
def saved(monkeypatch):
    """The figures the plotting functions save (kept open instead of closed)."""
    figures = []
    monkeypatch.setattr(plots.plt, "close", figures.append)
    return figures


def overlaps(fig) -> list[tuple[str, str]]:
    """Pairs of drawn parts whose boxes overlap: each panel and colour bar with its titles and labels, the
    suptitle and the legends."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    parts = [(ax.get_title() or ax.get_ylabel() or f"axes {i}", ax.get_tightbbox(renderer))
             for i, ax in enumerate(fig.axes)]
    parts += [(fig._suptitle.get_text(), fig._suptitle.get_window_extent(renderer))] if fig._suptitle else []
    parts += [("legend", legend.get_window_extent(renderer)) for legend in fig.legends]
    return [(a, b) for (a, box_a), (b, box_b) in combinations(parts, 2) if box_a.overlaps(box_b)]


def test_mission_figure_labels_its_axes_colour_bars_and_vehicles(lake, mission, tmp_path):
    mu, sigma = (to_map(lake, mission[k][None])[0] for k in ("mu", "sigma"))
    fig = plots.mission_figure(mission["field"], mu, sigma, mission["paths"], lake.nav, "8 missions: nSoR 0.999")
    maps, bars = fig.axes[:3], fig.axes[3:]
    assert [ax.get_title() for ax in maps] == ["ground truth + paths (o: start)", "model mean", "model uncertainty"]
    assert [bar.get_ylabel() for bar in bars] == ["field (normalised)", "model mean mu (normalised)",
                                                  "model std sigma (normalised)"]
    assert all(ax.get_xlabel() == "column (cell)" for ax in maps) and maps[0].get_ylabel() == "row (cell)"
    (legend,) = fig.legends
    # the names the logs give the same vehicles (planning.write_log's ids of a simulated mission)
    log = planning.write_log(tmp_path / "log.csv", mission["paths"], torch.zeros(6, 3))
    ids = sorted({int(r.split(",")[1]) for r in log.read_text().splitlines()[1:]})
    assert [t.get_text() for t in legend.get_texts()] == [plots.vehicle_label(v) for v in ids]
    assert overlaps(fig) == []


def test_paths_and_local_gp_figures_have_no_overlapping_labels(lake, mission, saved, tmp_path):
    results = [SimpleNamespace(label=name, example=mission) for name in ("D-DQL", "LMPP", "RWPP", "EG-PSO")]
    title = "algae (paper scenario), 3 agent(s), 4 missions"
    plots.paths_per_planner(results, lake, tmp_path / "paths.png", title)
    plots.local_gp_panels(mission, lake, tmp_path / "local_gp.png", title)
    paths, local = saved
    assert overlaps(paths) == [] and overlaps(local) == []
    assert [t.get_text() for t in paths.legends[0].get_texts()] == ["vehicle 0", "vehicle 1", "vehicle 2"]
    assert [ax.get_ylabel() for ax in local.axes[3:]] == ["field (normalised)", "fused mean mu (normalised)",
                                                            "fused std sigma (normalised)"]
    h, w = lake.shape
    assert local.axes[0].get_xlim() == (-0.5, w - 0.5)  # the zones' circles do not widen the shared extent
