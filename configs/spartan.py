"""SPARTAN benchmark config: ``configs/spartan.py[:variant]``.

Variants: ``default`` (46 six-minute episodes of 15 users, 128x128 frames),
``cpu`` (the same dataset and protocol at the size of a 2-core CPU: 64x64 cached
frames, a narrower ResNet-18, a shorter schedule; ``jspartan results --scale
cpu``, budget in docs/RESULTS.md), ``ship`` (the shipped unified network: the
``cpu`` network size on 64x64 frames with the full 10 + 10 epoch schedule, frames
rendered in the step; ``jspartan results --scale ship`` on a GPU), ``demo`` (short
episodes and small images for a CPU demo), ``tiny`` (tests).
``model`` and ``train`` hold the SPARTAN network and its two-stage schedule
(``jspartan train``); ``model.name`` picks the Table 4 row.
"""

import ml_collections

from common.errors import UserError
from jspartan.models import spartan as spartan_model
from sims import scene, users


def sim_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.timestep = scene.TIMESTEP  # physics step, s (the asset's)
    c.iterations = scene.ITERATIONS  # MJX's Newton iterations, at most (the asset's)
    c.ls_iterations = scene.LS_ITERATIONS  # line-search steps per iteration, at most
    c.substeps = 50  # physics steps per control tick -> 10 Hz frames and labels
    # Rollout length cap; episodes end hold_s after phase 5 starts, and a chunk stops with its
    # longest episode, so the cap only bounds a stalled run. The slowest users on a slow day
    # need ~650-700 s (600 s cut 2 of the first 16 default episodes off in phase 4).
    c.episode_s_max = 900.0
    c.hold_s = 5.0
    # Operators' speed multiplier (demo episodes are faster).
    c.speed_scale = 1.2
    # Scales each user's chance of a misaimed release (0: none) and the planning pauses and
    # looks between pieces of work (0: none). Misses 0.8, pauses 1.0 and speed 1.2 (which also
    # divides the pauses; 0.8 and 1.0 before the novice habits): with the per-phase skill and
    # misses (phase_spread) and the habits (novice) the default episodes last 5-7 minutes
    # (docs/SIMULATOR.md).
    c.place_miss_scale = 0.8
    # Two-handed overlap of the population in [0, 1] (sims.users): 0 one hand at a time but
    # for handovers, 1 every free hand takes work at once (the fully parallel operator).
    c.bimanual = users.BIMANUAL_DEFAULT
    c.pause_scale = 1.0
    # Slow movers deliberate longer: pauses times slowness ** pause_pace (sims.users.PAUSE_PACE;
    # 0: independent of pace).
    c.pause_pace = users.PAUSE_PACE
    # Variation of a user between episodes, the form of the day (sims.users.episode_form:
    # pace, pauses, per-phase pauses; 0: every episode of a user alike).
    c.episode_spread = 1.0
    # Uneven learning of the phases (sims.users.at_phase: per-user, per-phase pace and
    # misaimed releases; 0: every phase at the user's own pace).
    c.phase_spread = 1.0
    # Novice habits (sims.users, per user: regrasps, reaches broken off or turned to another
    # ring, carries turned from a wrong peg, rings put on a wrong peg and moved again, the
    # idle hand looking around): scales every user's chance of each (0: none, bit for bit
    # the operator without them).
    c.novice = users.NOVICE_DEFAULT
    # Ring physics: mjx, mujoco (MuJoCo C on the host, several times MJX's pace on a CPU) or
    # auto = mujoco on CPU, mjx on an accelerator (sims.mjc_physics).
    c.physics = "auto"
    c.chunk = 16  # scenes per vmapped call on CPU (keep <= 16: MJX deadlock, docs/bench/sim.md)
    c.chunk_gpu = 1024  # scenes per vmapped call on an accelerator
    # MJX's solver loops: loops, unrolled, scanned, or auto = unrolled on an accelerator, loops
    # on CPU (why, with the measured figures: sims.env.solver_mode).
    c.solver = "auto"
    return c


def model_config() -> ml_collections.ConfigDict:
    """The network (``jspartan.models.spartan.default_config`` plus the row ``name``)."""
    c = spartan_model.default_config()
    c.name = "spartan"  # spartan (unified network), frame_only or prior (baselines)
    c.image_size = (128, 128)  # frames are rendered at this size during training
    c.dtype = "auto"  # bfloat16 on GPU, float32 on CPU
    return c


def train_config() -> ml_collections.ConfigDict:
    """Two-stage schedule of the SPARTAN paper (AdamW, wd 2e-4, 1e-4 then 5e-5)."""
    c = ml_collections.ConfigDict()
    c.seed = 0  # training seed (init, sampling, augmentation); c.seed is the dataset's
    c.batch_size = 16  # chunks per step (a multiple of the local device count)
    c.chunk_len = 32  # label-rate frames per chunk: 32 - T + 1 windows share their frames
    c.stage1_epochs = 10.0  # phase CE + anticipation MSE
    c.stage2_epochs = 10.0  # adds the per-arm verb/target CE
    c.warmup_epochs = 5.0  # linear warm-up of each stage, then cosine decay
    c.lr1 = 1e-4
    c.lr2 = 5e-5
    c.weight_decay = 2e-4
    c.ant_weight = 1.0
    c.triplet_weight = 1.0
    c.renderer = "raycast"  # sims.render; "splat" is a cheap stand-in for CPU tests
    c.augment = True  # randomised camera, light and colour per chunk
    c.offset_jitter = True  # sample the 1 Hz frames at a random offset within the stride
    # Frame cache (training.frame_cache): > 0 renders every label-rate frame once per draw
    # (K draws, each its own camera/light and sub-stride offset) and trains on those uint8
    # frames; 0 renders every chunk on the fly (the GPU path).
    c.cache_draws = 0
    c.cache_seed = 0  # augmentation seed of the cached draws (shared by every row and seed)
    c.max_steps = -1  # > 0: stop after this many steps (tests, benches)
    c.checkpoint_every = 500  # steps
    c.keep_checkpoints = 2
    c.log_every = 20
    c.split = "paper"  # paper (41/5 episodes) or users (leave users out)
    c.split_seed = 0
    c.n_users_out = 2
    c.eval_batch = 128  # frames per backbone call at evaluation
    c.prior_bin_s = 10.0  # elapsed-time bin of the phase prior baseline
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
    c.model = model_config()
    c.train = train_config()
    if variant == "default":
        pass
    elif variant == "cpu":
        # The default dataset (46 episodes, 15 users, 41/5 split); the network and schedule
        # sized for a 2-core CPU from `jspartan bench train` (docs/RESULTS.md, "CPU scale").
        c.render.height = c.render.width = 64
        c.model.image_size = (64, 64)
        c.model.num_filters = 16  # ResNet-18 at a quarter of its width: 16-32-64-128
        c.model.d_model = 128
        c.model.arm_hidden = c.model.head_hidden = 128
        c.train.cache_draws = 4  # 4 rendered draws per label-rate frame (offsets 0, 2, 5, 7)
        c.train.batch_size = 8
        c.train.stage1_epochs = c.train.stage2_epochs = 1.5  # 327 steps in all
        c.train.warmup_epochs = 0.25
        c.train.lr1, c.train.lr2 = 1e-3, 5e-4
        c.train.checkpoint_every = 100
        c.train.log_every = 20
    elif variant == "ship":
        # The default dataset and protocol; the network of the cpu scale (fast on a 2-core
        # CPU: the demo and the closed loop run it) with the full schedule of `default`
        # (10 + 10 epochs, batch 16 x 32, 5-epoch warm-ups) at a learning rate between the
        # paper's 1e-4 (full width) and the cpu scale's 1e-3 (366 steps) for the narrower net.
        c.render.height = c.render.width = 64
        c.model.image_size = (64, 64)
        c.model.num_filters = 16
        c.model.d_model = 128
        c.model.arm_hidden = c.model.head_hidden = 128
        c.train.lr1, c.train.lr2 = 5e-4, 2.5e-4
    elif variant == "demo":
        c.episodes = 8
        c.users = 4
        # A task that finishes in about a minute: quick, two-handed operators without
        # planning pauses (all six phases in every episode; the cap only bounds a stall).
        c.sim.episode_s_max = 150.0
        c.sim.speed_scale = 4.0
        c.sim.bimanual = 1.0
        c.sim.pause_scale = 0.0
        c.sim.place_miss_scale = 1.0
        c.sim.episode_spread = 0.0
        c.sim.phase_spread = 0.0
        c.sim.novice = 0.0
        c.sim.chunk = 4
        c.render.height = c.render.width = 64
        # A few CPU minutes: a small backbone on 64x64 frames, short schedule.
        c.model.backbone = "tiny"
        c.model.image_size = (64, 64)
        c.model.d_model = 64
        c.model.num_heads = 2
        c.model.arm_hidden = c.model.head_hidden = 64
        c.train.batch_size = 4
        c.train.stage1_epochs = c.train.stage2_epochs = 6
        c.train.warmup_epochs = 1
        c.train.lr1, c.train.lr2 = 1e-3, 5e-4
        c.train.checkpoint_every = 50
        c.train.log_every = 5
        c.train.n_users_out = 1
    elif variant == "tiny":
        c.episodes = 2
        c.users = 2
        c.sim.episode_s_max = 3.0
        c.sim.speed_scale = 3.0
        c.sim.chunk = 2
        c.render.height = c.render.width = 32
        name = c.model.name
        c.model = spartan_model.tiny_config()
        c.model.name = name
        c.model.dtype = "auto"
        c.train.batch_size = 4
        c.train.chunk_len = 8
        c.train.stage1_epochs = c.train.stage2_epochs = 1
        c.train.warmup_epochs = 1
        c.train.lr1, c.train.lr2 = 1e-3, 5e-4
        c.train.max_steps = 6
        c.train.checkpoint_every = 2
        c.train.log_every = 1
        c.train.n_users_out = 1
        c.train.eval_batch = 16
    else:
        raise UserError(
            f"unknown spartan config variant '{variant}': use default, cpu, ship, demo or tiny"
        )
    return c
