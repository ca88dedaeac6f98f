"""The env's maps, rewards and frames on fixed missions, against a recording: speed work must not move them.

``tests/data/golden.pt`` holds, for both benchmarks, a 4-mission batch of 3 vehicles flown 12 steps
by the seeded random safe policy: every step's rewards, mu and sigma after the first, middle and
last steps, and a sketch of the last state's frames in the centred and window views (each frame's
products with 8 fixed random vectors: a change of any pixel moves them, and the file stays small).
The code that trains and evaluates must reproduce them to float rounding (the local GPs run in
float64; a change of their arithmetic shows here first). Regenerate it only for a change that is
meant to move the results, and say so in the changelog:

    python tests/test_golden.py --write
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import step_mdp

from lgpmarl import build, dqn
from lgpmarl.config import BenchmarkConfig, ObservationConfig, TrainConfig
from lgpmarl.consensus import random_fleet_policy

GOLDEN = Path(__file__).parent / "data" / "golden.pt"
VIEWS = {"centred": ObservationConfig(), "window": ObservationConfig(view="window")}
pytestmark = pytest.mark.usefixtures("one_thread")


def record(benchmark: str, missions: int = 4, steps: int = 12) -> dict[str, torch.Tensor]:
    """One benchmark's maps, rewards and frames on the fixed missions (see the module's text)."""
    cfg = TrainConfig(agents=3, benchmark=BenchmarkConfig(name=benchmark))
    lake = build.mission_grid(cfg.benchmark, torch.device("cpu"))
    env = build.config_env(cfg, lake, num_envs=missions, seed=123)
    policy = random_fleet_policy(seed=5, moves=lake.moves)
    td = env.reset()
    mu, sigma, reward = [], [], []
    with torch.no_grad():
        for _ in range(steps):
            td = env.step(policy(td))
            nxt = td.get("next")
            mu.append(nxt.get("model_mu").clone())
            sigma.append(nxt.get("model_sigma").clone())
            reward.append(nxt.get(("agents", "reward")).clone())
            td = step_mdp(td)
        kept = [0, steps // 2, steps - 1]
        out = {"mu": torch.stack(mu)[kept], "sigma": torch.stack(sigma)[kept], "reward": torch.stack(reward)}
        for name, obs in VIEWS.items():
            renderer = dqn.make_renderer(lake, obs)
            out[f"frames_{name}"] = sketch(renderer(td.clone()).get(("agents", "observation")))
    return out


def sketch(frames: torch.Tensor, size: int = 8) -> torch.Tensor:
    """(..., size) float64 products of each frame (..., C, H, W) with fixed random vectors."""
    flat = frames.double().flatten(-3)
    probes = torch.randn(flat.shape[-1], size, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    return flat @ probes


def digest(arrays: dict[str, torch.Tensor]) -> str:
    """sha256 of the arrays' bytes: equal digests mean bit-identical results on this machine."""
    h = hashlib.sha256()
    for key in sorted(arrays):
        h.update(key.encode())
        h.update(arrays[key].contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("benchmark", ["algae", "wqp"])
def test_env_reproduces_the_recording(benchmark):
    golden = torch.load(GOLDEN, weights_only=True)[benchmark]
    now = record(benchmark)
    assert now.keys() == golden.keys()
    for key, want in golden.items():
        got = now[key]
        assert got.shape == want.shape and got.dtype == want.dtype, key
        # Float rounding only: another BLAS build may order a sum differently.
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5, msg=lambda m, k=key: f"{benchmark} {k}: {m}")


def test_frames_are_channels_last():
    """The renderer draws frames in the layout the network's convolutions read (no copy per batch)."""
    cfg = TrainConfig(agents=3)
    lake = build.mission_grid(cfg.benchmark, torch.device("cpu"))
    env = build.config_env(cfg, lake, num_envs=2, seed=0)
    td = env.reset()
    out = dqn.make_renderer(lake, ObservationConfig())(td).get(("agents", "observation"))
    assert out.flatten(0, 1).is_contiguous(memory_format=torch.channels_last)


if __name__ == "__main__":
    if "--write" in sys.argv:
        recorded = {b: record(b) for b in ("algae", "wqp")}
        GOLDEN.parent.mkdir(exist_ok=True)
        torch.save(recorded, GOLDEN)
        print("wrote", GOLDEN, {b: digest(r) for b, r in recorded.items()})
    else:
        print({b: digest(record(b)) for b in ("algae", "wqp")})
