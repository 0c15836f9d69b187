"""SARAS handover config: ``configs/saras.py[:variant]``.

Variants:
  ``default``: the paper's dataset (15 recordings, 5 per colour, ~20 s each,
    frames and kinematics at 10 Hz) and EdSkResNet LOSO training on 128x128
    frames (one H100; ``jspartan results --scale full --tasks saras,closed_loop``).
  ``results``: ``default`` plus every Table I ablation and the Table II
    look-ahead horizons (0.5 s, 1.0 s) in one run.
  ``cpu``: ``default``'s dataset and LOSO protocol at the size of a 2-core CPU
    (64x64 frames, a narrower ResNet-34, shorter schedules; ``jspartan results
    --scale cpu``, budget in docs/RESULTS.md).
  ``ship``: the shipped EdSkResNet: ``cpu``'s network size (fast in the CPU closed
    loop) with ``default``'s schedules (``jspartan results --scale ship`` on a GPU).
  ``demo``: 6 recordings, 64x64 frames, the tiny backbone: a CPU demo.
  ``tiny``: tests (2 short recordings, 32x32, a couple of steps).
"""

import ml_collections

from common.errors import UserError
from jspartan.models import saras_default_config, saras_tiny_config
from sims.render import default_render_config


def sim_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.substeps = 50  # physics steps (2 ms) per control tick -> 10 Hz frames and labels
    c.episode_s_max = 45.0  # rollout cap; a recording ends hold_s after the AS is home
    c.hold_s = 1.0
    c.speed_scale = 1.7  # operator speed multiplier: ~20 s recordings as in the paper
    c.chunk = 15  # recordings per vmapped call (keep <= 16 on CPU: MJX deadlock, docs/bench/sim.md)
    c.balanced = True  # colour = index % 3 (5 per colour for 15 recordings)
    c.adversarial = False  # MS cuts into the AS path and dawdles at the exchange
    # v_bar [m/s]: the stated bound on the speed of every point of the surgeon's instrument,
    # the closed loop's surgeon model (jspartan.loop reads it: the MPC keeps d_s from every
    # surgeon pose reachable at this speed). The scripted adversarial surgeon's tip peaked at
    # 52.7 mm/s (64 episodes of 40 s, kinematic physics, 50 Hz sampling); operators must stay
    # within it, and a surgeon above it is reported as a separate class (docs/FALSIFY.md).
    c.surgeon_speed_max = 0.06
    # Scale of the operators' human variability (waypoint offsets, pace, idle drift, jaw rest,
    # kinematic sensor bias and noise; sims.saras_operators.sample_variability, docs/SIMULATOR.md).
    # 0: every recording performs the nominal task with exact sensors.
    c.variability = 1.0
    # MJX's solver loops: loops, unrolled, scanned, or auto = unrolled on an accelerator, loops
    # on CPU (sims.env.solver_mode).
    c.solver = "auto"
    return c


def render_config(size: int) -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.height = c.width = size
    c.randomize = True
    c.dr = default_render_config()
    c.dr.cone_deg = 20.0  # the paper's endoscope orientations within a 20 degree cone
    # Ambient and endoscope light switched on and off between sittings.
    c.dr.ambient = (0.03, 0.3)
    c.dr.headlight = (0.05, 0.6)
    return c


def train_config() -> ml_collections.ConfigDict:
    c = ml_collections.ConfigDict()
    c.dataset = ""  # dataset directory; empty: generate this config's dataset in WORKDIR/data
    c.variants = ("EdSkResNet",)  # Table I rows to train (EdSkResNet trains skResNet as stage 1)
    c.lookahead_s = (0.0,)  # label shifts (s) of the EdSkResNet TCN (Table II: 0.5, 1.0)
    c.folds = 0  # leave-one-sample-out folds to run (0: one per recording)
    c.select_on = "val"  # checkpoint selection data: "val" (a training recording) or "test"
    c.select_by = "edit"  # the paper's order: edit-score gains first, then accuracy ("accuracy")
    # The paper's "reloads these weights": a worse evaluation restarts from the best weights.
    # Off by default: with selection on one held-out recording it pins training to an early
    # evaluation (stage 1 on the CPU demo; the temporal stage stays at its first evaluation:
    # docs/RESULTS.md, "SARAS design choices").
    c.reload_best = False
    c.class_weight = "sqrt_inv"  # loss weight per action: 1/sqrt(frequency) ("none": ones)
    c.seed = 0
    # Stage 1: per-frame networks (kClass, ResNet, sResNet, skResNet), Adam, cross-entropy.
    c.steps = 1200
    c.batch_size = 32
    c.lr = 3e-4
    c.eval_every = 100
    c.augment_shift = 4  # random image translation (pixels) during training
    # Stage 2: the ED-TCN on frozen spatial-kinematic features.
    c.tcn_steps = 600
    c.tcn_batch_size = 16
    c.tcn_lr = 1e-3
    c.tcn_schedule = "constant"  # or "cosine" (warm-up, then decay to 5 %)
    c.tcn_eval_every = 50
    # Stage-2 training windows: noise on the frozen features (times each feature's std) and
    # feature dropout, so that the frame evidence errs as on unseen recordings; loss weight
    # ((t + 1) / L) ** tcn_late_power toward the newest position (the one evaluated).
    c.tcn_feat_noise = 0.5
    c.tcn_feat_drop = 0.2
    c.tcn_late_power = 1.0
    c.eval_chunk = 256  # frames per forward pass at evaluation
    return c


def get_config(arg=None) -> ml_collections.ConfigDict:
    variant = arg or "default"
    c = ml_collections.ConfigDict()
    c.task = "saras"
    c.variant = variant
    c.seed = 0
    c.episodes = 15
    c.users = 5
    c.sim = sim_config()
    c.render = render_config(128)
    c.model = saras_default_config()
    c.model.image_size = (128, 128)
    c.model.dtype = "bfloat16"
    c.train = train_config()
    if variant == "default":
        pass
    elif variant == "results":
        c.train.variants = ("kClass", "ResNet", "sResNet", "skResNet", "EdSkResNet")
        c.train.lookahead_s = (0.0, 0.5, 1.0)
    elif variant == "cpu":
        c.render = render_config(64)
        c.model.image_size = (64, 64)
        c.model.num_filters = 8  # ResNet-34 at an eighth of its width: 8-16-32-64
        c.model.dtype = "float32"
        c.model.kin_features = 128
        c.model.tcn_channels = 64
        c.train.steps = 300
        c.train.batch_size = 8
        c.train.lr = 1e-3
        c.train.eval_every = 75
        c.train.tcn_steps = 200
        c.train.tcn_eval_every = 50
    elif variant == "ship":
        c.render = render_config(64)
        c.model.image_size = (64, 64)
        c.model.num_filters = 8
        c.model.dtype = "float32"  # the stored config is the CPU closed loop's too
        c.model.kin_features = 128
        c.model.tcn_channels = 64
    elif variant == "demo":
        c.episodes = 6
        c.users = 3
        c.sim.chunk = 6
        c.render = render_config(64)
        c.model = saras_tiny_config()
        c.model.image_size = (64, 64)
        c.model.seq_len = 40
        c.model.mhi_window = 20
        c.model.kin_window = 20
        c.train.steps = 300
        c.train.eval_every = 50
        c.train.batch_size = 16
        c.train.tcn_steps = 200
        c.train.folds = 2
    elif variant == "tiny":
        c.episodes = 2
        c.users = 2
        c.sim.episode_s_max = 20.0
        c.sim.speed_scale = 3.0
        c.sim.chunk = 2
        c.render = render_config(32)
        c.model = saras_tiny_config()
        c.train.steps = 2
        c.train.eval_every = 1
        c.train.batch_size = 4
        c.train.tcn_steps = 2
        c.train.tcn_batch_size = 2
        c.train.tcn_eval_every = 1
        c.train.folds = 2
        c.train.select_on = "test"  # two recordings leave none for a separate selection one
        c.train.augment_shift = 1
    else:
        raise UserError(
            f"unknown saras config variant '{variant}': use default, results, cpu, ship, demo "
            "or tiny"
        )
    return c
