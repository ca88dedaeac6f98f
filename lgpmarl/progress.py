"""A console progress bar (tqdm) over training missions, with ETA and the latest figures."""

from __future__ import annotations

from tqdm import tqdm


class Progress:
    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        self.bar = tqdm(total=total, initial=done, unit="mission", disable=not enabled, dynamic_ncols=True)

    def update(self, n: int, scalars: dict[str, float]) -> None:
        shown = {k.split("/")[-1]: f"{v:.3g}" for k, v in scalars.items()
                 if k in ("train/nsor", "eval/nsor", "train/loss", "train/epsilon", "time/frames_per_s")}
        self.bar.set_postfix(shown, refresh=False)
        self.bar.update(n)

    def close(self) -> None:
        self.bar.close()
