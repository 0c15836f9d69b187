"""``jspartan generate``: batched MJX rollouts written as a dataset.

Each episode i is rolled out from ``fold_in(PRNGKey(seed), i)`` by user
``i % users`` (users drawn from the seed), so an episode's content does not
depend on the chunking or on which episodes were already on disk: re-running
skips finished episodes and a run killed mid-way resumes where it stopped.
Same seed and platform give identical files (checked by a test).

The manifest is written before the first episode and rewritten after each
finished one (every file atomically), so a run killed at any moment, even
inside its first chunk, resumes on the next run of the same command and ends
with the same bytes as an uninterrupted run. Every check (config values, the
output folder, a dataset of another config) runs before anything is written.
"""

from __future__ import annotations

import hashlib
import json
import os
import time

import jax
import numpy as np
from tqdm import tqdm

from common import platforms
from common.errors import UserError
from jspartan import files
from jspartan.config import load_config
from jspartan.data import dataset as D
from jspartan.options import nonneg_int, positive_int
from sims import saras_task, scene, spartan_task

TASKS = ("spartan", "saras")


def add_arguments(p):
    p.add_argument("--task", default="spartan", help="spartan or saras")
    p.add_argument(
        "--config", default=None, help="configs/<task>.py[:variant] (default: the task's)"
    )
    p.add_argument(
        "--episodes", type=positive_int, default=None, help="number of episodes (config default)"
    )
    p.add_argument("--users", type=positive_int, default=None, help="number of simulated users")
    p.add_argument("--seed", type=nonneg_int, default=None)
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="config override"
    )
    p.add_argument("--quiet", action="store_true")


def config_from_args(args):
    if args.task not in TASKS:
        raise UserError(f"unknown task '{args.task}': use one of {', '.join(TASKS)}")
    overrides = list(args.set)
    for flag in ("episodes", "users", "seed"):
        v = getattr(args, flag)
        if v is not None:
            overrides.append(f"{flag}={v}")
    return load_config(args.config or f"{args.task}", overrides, task=args.task)


def run(args):
    cfg = config_from_args(args)
    summary = generate(cfg, args.out, progress=not args.quiet)
    print(json.dumps(summary))
    return 0


def _task_module(task):
    return spartan_task if task == "spartan" else saras_task


def chunk_size(cfg, platform: str, n_devices: int) -> int:
    """Episodes per vmapped call: a function of the config and the machine only
    (:func:`common.platforms.dataset_chunk`; a 4-episode CPU run does not pad to 16
    scenes, and it does not depend on how many episodes are left)."""
    return platforms.dataset_chunk(cfg, platform, n_devices)


def scene_checksum(task: str) -> str:
    """SHA-256 of the task's MJCF asset: the physics an episode was stepped with."""
    with open(scene.asset_path(task), "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def _new_manifest(cfg, config_json: dict, scene_sha: str) -> dict:
    return {
        "format": D.FORMAT_VERSION,
        "task": cfg.task,
        "config": config_json,
        "seed": cfg.seed,
        "scene_sha256": scene_sha,
        "versions": D.package_versions(),
        "episodes": [],
    }


def open_output(cfg, out: str) -> dict:
    """The manifest to complete in ``out`` (a new one for a new folder); writes nothing.

    Refuses a file, an unwritable folder, a folder that is not a dataset, and a
    dataset of another config or scene.
    """
    files.check_output_dir(out, "--out")
    config_json = json.loads(cfg.to_json(sort_keys=True))
    scene_sha = scene_checksum(cfg.task)
    manifest = D.read_manifest(out)
    if manifest is None:
        if os.path.isdir(out) and any(not n.startswith(".") for n in os.listdir(out)):
            raise UserError(
                f"--out '{out}' exists and is not a jspartan dataset: choose an empty or new folder"
            )
        return _new_manifest(cfg, config_json, scene_sha)
    if manifest.get("config") != config_json:
        old = manifest.get("config") or {}
        raise UserError(
            f"'{out}' holds a dataset of another config ({old.get('variant')}, "
            f"{old.get('episodes')} episodes): choose another --out or delete it"
        )
    if manifest.get("scene_sha256") != scene_sha:
        raise UserError(
            f"'{out}' was generated with another {cfg.task} scene (sims/assets/{cfg.task}.xml "
            "changed since): resuming would mix physics; choose another --out or delete it"
        )
    return manifest


def generate(cfg, out: str, progress: bool = True) -> dict:
    """Generates (or completes) the dataset of ``cfg`` in ``out``; returns a summary."""
    manifest = open_output(cfg, out)
    task = _task_module(cfg.task)
    meta = task.dataset_meta(cfg)
    done = D.finished_episodes(out, manifest)
    entries = {e["index"]: e for e in manifest["episodes"] if e["index"] in done}
    todo = [i for i in range(cfg.episodes) if i not in done]
    manifest.update(meta)

    def record():
        manifest["episodes"] = [entries[k] for k in sorted(entries)]
        D.write_manifest(out, manifest)

    t0 = time.time()
    run_chunk = task.make_chunk_runner(cfg) if todo else None
    record()  # before the first episode: a run killed from here on resumes
    for folder in (out, os.path.join(out, "episodes")):
        files.remove_stale_temporaries(folder)
    if todo:
        chunk = chunk_size(cfg, platforms.current_platform(), jax.device_count())
        bar = tqdm(total=len(todo), desc=f"generate {cfg.task}", unit="ep", disable=not progress)
        for s in range(0, len(todo), chunk):
            idx = todo[s : s + chunk]
            padded = idx + [idx[-1]] * (chunk - len(idx))  # static batch: no recompilation
            simulated = lambda t: bar.set_postfix_str(f"{t / meta['fps']:.0f} s simulated")
            episodes = run_chunk(np.asarray(padded), progress=simulated)
            for j, i in enumerate(idx):
                arrays = {k: v[j] for k, v in episodes.items()}
                arrays = task.finish_episode(cfg, i, arrays)
                sha = D.write_episode(out, i, arrays)
                entries[i] = {
                    "index": i,
                    "file": D.episode_name(i),
                    "sha256": sha,
                    "user": int(i % cfg.users),
                    "frames": int(len(arrays["phase"])),
                    **task.episode_summary(arrays),
                }
                record()
                bar.update(1)
        bar.close()
    return {
        "out": out,
        "episodes": len(entries),
        "generated": len(todo),
        "skipped": cfg.episodes - len(todo),
        # Episodes that reached the task's end before the length cap (SPARTAN: phase 5 held;
        # SARAS: the ring released on target): fewer than ``episodes`` at default lengths means
        # operators that stalled.
        "complete": sum(bool(e.get("complete", False)) for e in entries.values()),
        "seconds": round(time.time() - t0, 2),
        "device": jax.devices()[0].platform,
    }
