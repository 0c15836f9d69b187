"""Resumable stages of a long run: done markers, wall seconds, one progress line per stage.

``StageRunner(out, plan)`` runs named stages in order. A finished stage leaves
``OUT/stages/<name>.json`` (written atomically: temporary file, fsync, rename)
holding its JSON result and wall seconds; running the same plan again returns
the recorded result of every finished stage without running it, so a run
killed at any moment (SIGKILL included) and started again redoes at most the
stage that was running. A stage whose own outputs are resumable (training
checkpoints, dataset episodes) picks up inside itself as well.

Progress: one line per stage, ``[i/n] name: done in S s | elapsed E s | ETA R s``,
where elapsed is the recorded seconds of every finished stage (across
restarts) and the ETA is the plan's predicted seconds of the remaining stages
scaled by measured / predicted of the finished ones.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable

from jspartan.files import atomic_write_bytes

STAGES_DIR = "stages"


def log_line(msg: str) -> None:
    """Prints one progress line now (not when the output buffer fills)."""
    print(msg, flush=True)


class StageRunner:
    """Runs the stages of ``plan`` ({name: predicted seconds}, in order) under ``out``."""

    def __init__(self, out: str, plan: dict[str, float], log: Callable[[str], None] = log_line):
        self.out, self.plan, self.log = out, dict(plan), log
        self.dir = os.path.join(out, STAGES_DIR)

    def _path(self, name: str) -> str:
        return os.path.join(self.dir, f"{name}.json")

    def record(self, name: str) -> dict | None:
        """The marker of a finished stage ({result, seconds, ...}) or None."""
        path = self._path(name)
        if not os.path.exists(path):
            return None
        with open(path) as f:
            return json.load(f)

    def seconds(self) -> dict[str, float]:
        """Wall seconds of every finished stage of the plan, in plan order."""
        out = {}
        for name in self.plan:
            rec = self.record(name)
            if rec is not None:
                out[name] = rec["seconds"]
        return out

    def elapsed(self) -> float:
        return float(sum(self.seconds().values()))

    def eta(self) -> float:
        """Predicted seconds of the unfinished stages, scaled by how the finished ones went."""
        done = self.seconds()
        pred_done = sum(self.plan[n] for n in done)
        scale = (sum(done.values()) / pred_done) if pred_done > 0 else 1.0
        return scale * sum(p for n, p in self.plan.items() if n not in done)

    def _line(self, name: str, what: str) -> None:
        names = list(self.plan)
        i = names.index(name) + 1 if name in names else 0
        self.log(
            f"[{i}/{len(names)}] {name}: {what} | elapsed {self.elapsed():.0f} s | "
            f"ETA {self.eta():.0f} s"
        )

    def run(self, name: str, fn: Callable[[], dict]) -> dict:
        """``fn()``'s JSON result, from the marker when the stage already finished."""
        rec = self.record(name)
        if rec is not None:
            self._line(name, f"finished earlier ({rec['seconds']:.0f} s), skipped")
            return rec["result"]
        t0 = time.time()
        result = fn()
        self._finish(name, result, time.time() - t0)
        return result

    def skip(self, name: str, reason: str) -> dict:
        """Marks ``name`` as not run (``{"skipped": reason}``), so a rerun decides the same."""
        rec = self.record(name)
        if rec is not None:
            return rec["result"]
        self._finish(name, {"skipped": reason}, 0.0)
        return {"skipped": reason}

    def _finish(self, name: str, result: dict, seconds: float) -> None:
        rec = {"name": name, "seconds": round(seconds, 2), "result": result}
        os.makedirs(self.dir, exist_ok=True)
        atomic_write_bytes(self._path(name), json.dumps(rec, indent=1, sort_keys=True).encode())
        what = result.get("skipped") if isinstance(result, dict) else None
        self._line(name, f"skipped ({what})" if what else f"done in {seconds:.0f} s")
