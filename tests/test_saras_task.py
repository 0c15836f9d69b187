"""SARAS task: scene geoms, scripted handover, labels and phases, dataset stats.

References: the compiled MJCF (MuJoCo C's ``mj_forward`` geom poses), the
simulator's grasp state (independent of the operators' label logic), a
pinhole projection of the square centres through MuJoCo's camera pose, the
paper's action/phase table (section II-B), and direct counts from the files.
"""

import mujoco
import numpy as np
import pytest

from jspartan.config import load_config
from jspartan.data import dataset as D
from jspartan.data.stats import knn_probe, saras_stats
from sims import saras_layout as S
from sims import saras_operator_modes as SOM
from sims import saras_scene, scene
from sims import saras_task as T

# One worker, in order: later tests reuse the earlier ones' compiled rollouts (conftest.py).
pytestmark = pytest.mark.xdist_group("sim-data")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from jspartan.data.generate import generate

    cfg = load_config("configs/saras.py:tiny")
    root = str(tmp_path_factory.mktemp("saras") / "data")
    summary = generate(cfg, root, progress=False)
    # Every tiny recording ends with the ring released on target: the summary counts them.
    assert summary["complete"] == summary["episodes"] == cfg.episodes
    return cfg, root, D.open_dataset(root)


def test_asset_matches_builder():
    """The committed sims/assets/saras.xml is scene.build_xml('saras') (orientation 0)."""
    with open(scene.asset_path("saras")) as f:
        assert f.read() == scene.build_xml("saras") == saras_scene.model_xml(0)


def test_squares_visual_only_at_their_places():
    """For every orientation, MuJoCo places square_<colour> at square_xy(k) with yaw
    k * 90 deg, and the squares and exchange patch never collide (contype 0)."""
    seen = set()
    for k in range(S.N_ORIENT):
        m = mujoco.MjModel.from_xml_string(saras_scene.model_xml(k))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        for c, name in enumerate(S.COLOURS):
            g = m.geom(f"square_{name}").id
            assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
            np.testing.assert_allclose(d.geom_xpos[g][:2], np.asarray(S.square_xy(k))[c], atol=1e-5)
            x_axis = d.geom_xmat[g].reshape(3, 3)[:, 0]
            np.testing.assert_allclose(
                x_axis[:2], [np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)], atol=1e-5
            )
            seen.add((c, tuple(np.round(d.geom_xpos[g][:2], 4))))
        g = m.geom("exchange_area").id
        assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
    assert len(seen) == 3 * S.N_ORIENT  # every orientation puts each colour somewhere new


def test_render_shows_squares_where_the_camera_projects_them():
    """render_ids at the nominal camera: the pixel of each square centre, projected with
    MuJoCo's camera pose and fovy (pinhole), belongs to that square; two orientations."""
    import jax.numpy as jnp

    from sims import render as R

    h = w = 64
    frame = T.SarasFrame(
        ring_pos=jnp.concatenate([jnp.asarray(S.PARK_XY), jnp.full((4, 1), 0.0016)], 1),
        ring_quat=jnp.tile(jnp.array([1.0, 0, 0, 0]), (4, 1)),
        tip=jnp.array([[-0.12, -0.05, 0.10, 0.0], [0.12, -0.05, 0.10, 0.0]]),
        tip_vel=None,
        grip=jnp.ones(2),
        held=None,
        action=None,
        phase=None,
        mode=None,
    )
    for k in (0, 1):
        m = mujoco.MjModel.from_xml_string(saras_scene.model_xml(k))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        cam = m.camera("endoscope").id
        pos, mat = d.cam_xpos[cam], d.cam_xmat[cam].reshape(3, 3)
        f = 0.5 * h / np.tan(np.deg2rad(m.cam_fovy[cam]) / 2)
        rs = saras_scene.render_scene(k)
        ids = np.asarray(R.render_ids(frame, R.nominal_render_params(rs), h, w, scene=rs))
        names = R.object_names(rs)
        for name in S.COLOURS:
            v = mat.T @ (d.geom_xpos[m.geom(f"square_{name}").id] - pos)
            col = int(w / 2 + f * v[0] / -v[2])
            row = int(h / 2 - f * v[1] / -v[2])
            assert names[ids[row, col]] == f"square_{name}", (k, name)


def test_action_table_matches_the_paper():
    """Hand-worked (MS mode, AS mode) -> action cases and the paper's three phases."""
    cases = [
        (SOM.MS_START, SOM.AS_WAIT, 0),
        (SOM.MS_REACH, SOM.AS_WAIT, 0),
        (SOM.MS_DESCEND, SOM.AS_WAIT, 1),
        (SOM.MS_PRESENT, SOM.AS_WAIT, 1),
        (SOM.MS_TO_EXCH, SOM.AS_WAIT, 2),
        (SOM.MS_AT_EXCH, SOM.AS_WAIT, 2),
        (SOM.MS_AT_EXCH, SOM.AS_GO, 3),
        (SOM.MS_AT_EXCH, SOM.AS_CLOSE, 4),
        (SOM.MS_OPEN, SOM.AS_HOLD, 4),
        (SOM.MS_AT_EXCH, SOM.AS_REIN, 4),
        (SOM.MS_HOME, SOM.AS_CARRY, 5),
        (SOM.MS_DONE, SOM.AS_OPEN, 6),
        (SOM.MS_DONE, SOM.AS_HOME, 7),
    ]
    for ms, as_, want in cases:
        assert int(SOM.action_of(ms, as_)) == want, (SOM.MS_MODES[ms], SOM.AS_MODES[as_])
    assert [int(SOM.phase_of(a)) for a in range(8)] == [0, 0, 1, 1, 1, 2, 2, 2]


def test_recordings_follow_the_task(tiny):
    """Each recording runs A01..A08 once, in order, phases 0, 1, 2 in order; against the
    simulator's grasp state: nobody holds the ring in A01, the MS holds it in A03, the
    AS alone holds it in A06, and the ring ends inside the square of its colour."""
    cfg, root, m = tiny
    assert len(m["episodes"]) == cfg.episodes
    for e in m["episodes"]:
        ep = D.read_episode(root, e["index"])
        act, held, ring = ep["action"], ep["held"], int(T.scalar(ep["ring"]))
        labs, _ = T.runs(act)
        assert list(labs) == list(range(8))
        assert list(T.runs(ep["phase"])[0]) == [0, 1, 2]
        np.testing.assert_array_equal(ep["phase"], SOM.PHASE_OF_ACTION[act])
        assert np.all(held[act == 0] == -1)
        assert np.all(held[act == 2, 0] == ring)
        assert np.all((held[act == 5, 1] == ring) & (held[act == 5, 0] != ring))
        colour, orient = int(T.scalar(ep["colour"])), int(T.scalar(ep["orient"]))
        assert ring == S.RING_OF_COLOUR[colour]
        sq = S.square_xy_np(orient)[colour]
        assert np.all(np.abs(ep["ring_pos"][-1, ring, :2] - sq) < S.SQUARE_HALF)
        assert bool(T.scalar(ep["complete"]))
        # Parked rings stay far behind the board, out of the camera's view.
        others = [i for i in range(4) if i != ring]
        assert np.all(ep["ring_pos"][:, others, 1] > 0.25)


def test_stats_count_the_files(tiny):
    """`jspartan stats` numbers against counts taken directly from the episode files."""
    cfg, root, m = tiny
    s = saras_stats(root, m)
    eps = [D.read_episode(root, e["index"]) for e in m["episodes"]]
    assert s["frames"] == sum(len(ep["action"]) for ep in eps)
    assert s["actions_in_order"] == s["phases_in_order"] == s["complete"] == len(eps)
    colours = [int(T.scalar(ep["colour"])) for ep in eps]
    assert s["per_colour"] == {c: colours.count(i) for i, c in enumerate(S.COLOURS)}
    a01 = [np.sum(ep["action"] == 0) / 10.0 for ep in eps]
    assert s["action_duration_s"]["A01"]["mean"] == pytest.approx(np.mean(a01))
    assert s["duration_s"]["mean"] == pytest.approx(np.mean([len(ep["action"]) / 10 for ep in eps]))


def test_labels_begin_with_their_motion(tiny):
    """Frame t holds the scene after tick t and the label of the modes that commanded that
    tick: against the simulator's own velocity record, each frame's displacement is the
    velocity applied during its tick (``tip[t] - tip[t-1] = dt * tip_vel[t]``), and the
    assistant's jaws start closing on the first A05 frame (its close command), not one
    or two frames before or after the label (the former bookkeeping stored the state before
    the tick with the mode chosen during it: labels led the motion)."""
    cfg, root, m = tiny
    dt = 1.0 / float(m["fps"])
    for e in m["episodes"]:
        ep = D.read_episode(root, e["index"])
        tip, vel = ep["tip"][:, :, :3].astype(np.float64), ep["tip_vel"][:, :, :3]
        np.testing.assert_allclose(np.diff(tip, axis=0), dt * vel[1:], atol=2e-5)
        b = int(np.argmax(ep["action"] == 4))  # first A05 frame
        g = ep["grip"][:, 1]
        assert g[b] < g[b - 1] - 1e-3, (b, g[b - 3 : b + 2])
        assert abs(g[b - 1] - g[b - 2]) < 1e-6, (b, g[b - 3 : b + 2])


def test_kinematics_probe_against_hand_worked_cases():
    """The leave-one-recording-out k-NN probe: features that separate the labels give
    100 %; the same recordings with one recording's labels swapped give 0 % (each one is
    classified from the other); fewer than two recordings give None."""
    x0 = np.array([[0.0], [1.0], [10.0], [11.0]])
    x1 = np.array([[0.5], [10.5]])
    y0, y1 = np.array([0, 0, 1, 1]), np.array([0, 1])
    assert knn_probe([x0, x1], [y0, y1], k=1)["accuracy"] == 100.0
    assert knn_probe([x0, x1], [y0, 1 - y1], k=1)["accuracy"] == 0.0
    assert knn_probe([x0], [y0])["accuracy"] is None


def test_stats_report_the_kinematics_probe(tiny):
    """`jspartan stats` reports the probe on the networks' kinematics (the sensors' readings,
    not the exact state): its figure is the probe run on ``kinematics_of`` of the files."""
    from jspartan.data.kinematics import kinematics_of

    cfg, root, m = tiny
    s = saras_stats(root, m)
    eps = [D.read_episode(root, e["index"]) for e in m["episodes"]]
    want = knn_probe([kinematics_of(ep) for ep in eps], [ep["action"] for ep in eps])
    assert s["kinematics_knn"] == want
    # The sensors' readings differ from the exact state (bias and noise at variability 1).
    assert not np.allclose(eps[0]["tip_meas"][:, :, :3], eps[0]["tip"][:, :, :3], atol=5e-4)
