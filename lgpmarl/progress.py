"""A console progress bar (tqdm) over training missions, with ETA and the latest figures, and a line per evaluation."""

from __future__ import annotations

from tqdm import tqdm

#: The bar's fields: scalar key -> (label, format). nSoR with three decimals, so 0.9998 is not rounded to "1".
FIELDS = {
    "train/nsor": ("train_nsor", "{:.3f}"),
    "eval/nsor": ("eval_nsor", "{:.3f}"),
    "train/loss": ("loss", "{:.3g}"),
    "train/epsilon": ("eps", "{:.2f}"),
    "time/frames_per_s": ("frames/s", "{:.0f}"),
}


class Progress:
    """The bar shows the last batch's training nSoR beside the last evaluation's, which it keeps between evaluations."""

    def __init__(self, total: int, done: int = 0, enabled: bool = True):
        self.total = total
        self.bar = tqdm(total=total, initial=done, unit="mission", disable=not enabled, dynamic_ncols=True)
        self.shown: dict[str, str] = {}

    def update(self, n: int, scalars: dict[str, float]) -> None:
        for key, (label, fmt) in FIELDS.items():
            if key in scalars:
                self.shown[label] = fmt.format(scalars[key])
        self.bar.set_postfix({label: self.shown[label] for label, _ in FIELDS.values() if label in self.shown},
                             refresh=False)
        self.bar.update(n)

    def evaluation(self, missions: int, nsor: float, best: float) -> None:
        """Print one line for an evaluation (above the bar when it is on), so a run without the bar shows its course."""
        line = f"{missions}/{self.total} missions: eval nSoR {nsor:.3f} (best {best:.3f})"
        if self.bar.disable:
            print(line, flush=True)
        else:
            self.bar.write(line)

    def close(self) -> None:
        self.bar.close()
