"""SPARTAN benchmark config: ``configs/spartan.py[:variant]``.

Variants: ``default`` (46 six-minute episodes of 15 users, 128x128 frames),
``demo`` (short episodes and small images for a CPU demo), ``tiny`` (tests).
"""

import ml_collections


def sim_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.substeps = 50  # physics steps (2 ms) per control tick -> 10 Hz frames and labels
    c.episode_s_max = 480.0  # rollout length cap; episodes end hold_s after phase 5 starts
    c.hold_s = 5.0
    c.speed_scale = 1.0  # operators' speed multiplier (demo episodes are faster)
    c.chunk = 16  # scenes per vmapped call (keep <= 16 on CPU: SIM-NOTES deadlock)
    return c


def get_config(arg=None) -> ml_collections.ConfigDict:
    variant = arg or "default"
    c = ml_collections.ConfigDict()
    c.task = "spartan"
    c.variant = variant
    c.seed = 0
    c.episodes = 46
    c.users = 15
    c.label_hz = 1.0  # the paper's annotation rate
    c.sim = sim_config()
    c.render = ml_collections.ConfigDict(dict(height=128, width=128, randomize=True))
    if variant == "default":
        pass
    elif variant == "demo":
        c.episodes = 8
        c.users = 4
        c.sim.episode_s_max = 60.0
        c.sim.speed_scale = 3.0
        c.sim.chunk = 4
        c.render.height = c.render.width = 64
    elif variant == "tiny":
        c.episodes = 2
        c.users = 2
        c.sim.episode_s_max = 3.0
        c.sim.speed_scale = 3.0
        c.sim.chunk = 2
        c.render.height = c.render.width = 32
    else:
        from jspartan.errors import UserError

        raise UserError(f"unknown spartan config variant '{variant}': use default, demo or tiny")
    return c
