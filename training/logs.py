"""Training logs: ``metrics.csv`` and TensorBoard event files in the workdir.

On resume, CSV rows past the restored step (logged after the last checkpoint
of a killed run) are dropped, so the file reads as one uninterrupted run.
"""

from __future__ import annotations

import csv
import os

from training.tfevents import EventWriter


class MetricLogger:
    """Appends ``{name: float}`` rows per step to CSV and to a TensorBoard event file in
    ``workdir/tb`` (:mod:`training.tfevents`; no TensorFlow or PyTorch import)."""

    def __init__(self, workdir: str, resume_step: int = 0, tensorboard: bool = True):
        self.path = os.path.join(workdir, "metrics.csv")
        self.fields: list[str] | None = None
        if os.path.exists(self.path):
            with open(self.path, newline="") as f:
                rows = list(csv.DictReader(f))
            keep = [r for r in rows if int(r["step"]) <= resume_step]
            if rows:
                self.fields = list(rows[0].keys())
            self._rewrite(keep)
        self.tb = None
        if tensorboard:
            purge = resume_step + 1 if resume_step > 0 else None
            self.tb = EventWriter(os.path.join(workdir, "tb"), purge_step=purge)

    def _rewrite(self, rows):
        tmp = self.path + ".tmp"
        with open(tmp, "w", newline="") as f:
            if self.fields:
                w = csv.DictWriter(f, self.fields)
                w.writeheader()
                w.writerows(rows)
        os.replace(tmp, self.path)

    def write(self, step: int, metrics: dict) -> None:
        row = {"step": int(step), **{k: float(v) for k, v in metrics.items()}}
        if self.fields is None:
            self.fields = list(row)
            self._rewrite([])
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, self.fields, extrasaction="ignore").writerow(row)
        if self.tb is not None:
            self.tb.add_scalars(row["step"], {k: v for k, v in row.items() if k != "step"})

    def close(self) -> None:
        if self.tb is not None:
            self.tb.close()
