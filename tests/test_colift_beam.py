"""Co-lift, beam layout: a long payload lifted by k arms spread along it; forces, gravity and contacts decide.

Every case uses k = n_arms / 2 (every other arm: one side of the beam, whose handles are symmetric about
its centre) and scripted macro-action sequences, as tests/test_colift_physics.py does for the ring.
"""

import mujoco
import numpy as np
import pytest

from avgm_arms import make_env
from avgm_arms.config import ConfigError
from avgm_arms.envs.colift import controllers as ctl
from avgm_arms.envs.colift.scene import (beam_arrangement, beam_bunched_tilt, beam_lean_lift, beam_lifters,
                                         beam_pitch)
from conftest import IDLE, REACH, RELEASE, play_reached, spread

SIZES = [4, 8, 12]


def beam(n, **kw):
    return make_env("colift", layout="beam", n_arms=n, min_lifters=kw.pop("k", n // 2), **kw)


@pytest.mark.parametrize("n", SIZES)
def test_beam_weight_and_size_are_derived(n):
    """Weight from the arms' force limit; length from the pad (one handle per arm, two pad widths apart);
    no lean of the beam on one end reaches the target under max_tilt, and bunched lifters tilt it past."""
    k = n // 2
    env = beam(n)
    ph, cfg = env.physics, env.cfg
    m, spec = ph.model, ph.spec
    weight = m.body_subtreemass[ph.payload_body] * -m.opt.gravity[2]
    F = spec.lift_force
    assert weight == pytest.approx((k - 0.5) * F, rel=1e-6)
    assert (k - 1) * F <= weight - 0.45 * F and k * F >= weight + 0.45 * F
    pad_width = 2 * m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "arm_0/pad"), 0]
    assert beam_pitch() == pytest.approx(2 * pad_width)
    geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "beam")
    assert 2 * m.geom_size[geom, 0] == pytest.approx(n * beam_pitch()) == pytest.approx(spec.beam_length)
    # handles on the centre line, one pitch apart, arms alternately on both sides, each facing its handle
    ph_reset = env.reset(seed=0)
    assert ph_reset is not None
    hx = np.sort(ph.handle_pos[:, 0] - ph.payload_pos[0])
    assert np.allclose(np.diff(hx), beam_pitch(), atol=2e-3)
    side, _, _ = beam_arrangement(n)
    assert (side > 0).sum() == (side < 0).sum() == n // 2
    assert np.all(np.sign(ph.base_pos[:, 1]) == side)
    max_tilt = np.deg2rad(cfg.max_tilt_deg)
    assert beam_lean_lift(n, max_tilt) < 0.75 * cfg.target_height
    assert beam_bunched_tilt(n, cfg.target_height + ctl.LIFT_OVERSHOOT) > 1.5 * max_tilt
    # nothing but physics moves it
    assert m.nmocap == 0 and m.neq == 0
    assert m.jnt_type[m.body_jntadr[ph.payload_body]] == mujoco.mjtJoint.mjJNT_FREE


@pytest.mark.parametrize("n", SIZES)
def test_beam_k_spread_lifters_raise_it_level(n):
    env, k = beam(n), n // 2
    for lifters in (spread(n, k), beam_lifters(n, k)):
        for others in ("never", "handle"):
            ret, infos, terms, at = play_reached(env, lifters, others, lift_steps=3)
            last = infos[-1]["arm_0"]
            assert at[lifters].all() and terms[-1] and last["success"], (n, lifters, others)
            assert last["payload_lift"] >= env.cfg.target_height
            assert np.rad2deg(last["payload_tilt"]) < 2.0, "spread symmetrically, it rises level"
            assert ret > -0.2 * n, (n, lifters, others, ret)


@pytest.mark.parametrize("n", SIZES)
def test_beam_k_bunched_at_one_end_tilt_it_and_fail(n):
    env, k = beam(n), n // 2
    for lifters in (list(range(k)), list(range(n - k, n))):  # either end
        ret, infos, terms, at = play_reached(env, lifters, "handle", lift_steps=3)
        assert at[lifters].all() and not any(terms), (n, lifters)
        tilt = np.rad2deg(infos[-1]["arm_0"]["payload_tilt"])
        assert tilt > 1.5 * env.cfg.max_tilt_deg, (n, lifters, tilt)
        assert max(i["arm_0"]["payload_lift"] for i in infos) > 0.02, "the lifters raise their end"
        assert ret < 0


@pytest.mark.parametrize("n", SIZES)
def test_beam_k_minus_1_never_lift_it(n):
    env, k = beam(n), n // 2
    for lifters in (spread(n, k - 1), beam_lifters(n, k - 1), list(range(k - 1)), list(range(n - k + 1, n))):
        for others in ("handle", "never"):
            ret, infos, terms, at = play_reached(env, lifters, others, lift_steps=3)
            assert at[lifters].all() and not any(terms), (n, lifters, others)
            assert not any(i["arm_0"]["success"] for i in infos)
            assert ret < 0


@pytest.mark.parametrize("n", [8, 12])
def test_beam_visibility_is_local_and_follows_reach_and_release(n):
    env = beam(n)
    assert env.cfg.view_radius is None and env.cfg.resolved_view_radius == pytest.approx(2.5 * beam_pitch())
    _, infos = env.reset(seed=0)
    at_reset = np.stack([infos[a]["visible"] for a in env.possible_agents])
    _, _, _, _, infos = env.step({a: REACH for a in env.possible_agents})
    seen = np.stack([infos[a]["visible"] for a in env.possible_agents])
    ph = env.physics
    assert (np.linalg.norm(ph.grip_pos - ph.handle_pos, axis=1) < 0.015).all(), "every pad on its handle"
    # each arm sees the pads on the two nearest handles either side: 2 at the ends, 4 in the middle
    slot = np.argsort(np.argsort(ph.handle_pos[:, 0]))
    near = (np.abs(slot[:, None] - slot[None, :]) <= 2) & ~np.eye(n, dtype=bool)
    np.testing.assert_array_equal(seen, near)
    assert seen.sum(axis=1).max() == 4 and seen.sum(axis=1).min() == 2
    assert not np.array_equal(seen, at_reset)
    # two arms release: the others lose sight of them, and they of the others
    gone = [2, n // 2 + 1]
    _, _, _, _, infos = env.step({a: (RELEASE if i in gone else IDLE) for i, a in enumerate(env.possible_agents)})
    after = np.stack([infos[a]["visible"] for a in env.possible_agents])
    assert not after[:, gone].any() and not after[gone][:, ~np.isin(np.arange(n), gone)].any()
    stay = np.setdiff1d(np.arange(n), gone)
    np.testing.assert_array_equal(after[np.ix_(stay, stay)], near[np.ix_(stay, stay)])
    # observation: the nearest visible arms fill the neighbour slots
    obs, *_ = env.step({a: (REACH if i in gone else IDLE) for i, a in enumerate(env.possible_agents)})
    assert all(obs[f"arm_{i}"][-15] == 1 for i in range(n))


def test_beam_observation_size_does_not_depend_on_n_arms():
    shapes = {make_env("colift", n_arms=3).observation_space("arm_0").shape}
    shapes |= {beam(n).observation_space("arm_0").shape for n in SIZES}
    assert len(shapes) == 1


def test_beam_pettingzoo_api():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(beam(4, seed=0), num_cycles=30)


@pytest.mark.parametrize("n", SIZES)
def test_beam_config_files(n):
    env = make_env(f"configs/colift_beam_{n}arms.yaml")
    assert env.cfg.layout == "beam" and env.cfg.n_arms == n and env.cfg.min_lifters == n // 2


def test_ring_stays_the_default():
    env = make_env("colift", n_arms=3)
    assert env.cfg.layout == "ring" and env.cfg.resolved_view_radius == 0.35
    assert env.physics.spec.drum_radius >= 0.2


@pytest.mark.parametrize("kw,field", [
    ({"layout": "table"}, r"layout.*'ring'.*'beam'"),
    ({"layout": "beam", "n_arms": 3}, r"n_arms \(3\) must be in 4\.\.12 for layout 'beam'"),
    ({"layout": "beam", "n_arms": 13}, r"n_arms"),
    ({"n_arms": 10}, r"n_arms \(10\) must be in 2\.\.8 for layout 'ring'"),
    ({"n_arms": 8, "min_lifters": 6}, r"min_lifters \(6\) must be in 2\.\.5 for layout 'ring'"),
    ({"layout": "beam", "n_arms": 8, "min_lifters": 5}, r"min_lifters \(5\) must be at most n_arms / 2"),
    ({"layout": "beam", "n_arms": 12, "min_lifters": 2}, r"press_force"),
    ({"layout": "beam", "n_arms": 12, "min_lifters": 6, "max_tilt_deg": 25.0}, r"max_tilt_deg"),
    ({"layout": "beam", "n_arms": 8, "min_lifters": 4, "view_radius": 0}, r"view_radius"),
])
def test_beam_bad_config_is_refused_naming_the_field(kw, field):
    with pytest.raises(ConfigError, match=field):
        make_env("colift", **kw)


def test_beam_recording_draws_the_beam(tmp_path):
    import rerun.chunk as rc

    from avgm_arms.recording import record_episodes
    from avgm_arms.rollout import make_policy

    env = beam(4)
    path = tmp_path / "beam.rrd"
    record_episodes(env, make_policy(env, "scripted"), path, episodes=1, seed=0, hz=10.0)
    static: dict[str, list] = {}
    for chunk in rc.RrdReader(str(path)).stream().to_chunks():
        if chunk.is_static:
            static.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())

    def col(entity, name):
        return [v for b in static[entity] if name in b.schema.names for v in b.column(name).to_pylist()]

    half = col("/world/payload/beam", "Boxes3D:half_sizes")[0][0]
    assert half == pytest.approx([env.physics.spec.beam_length / 2, 0.06, 0.03])
    assert all(col(f"/world/payload/handle_{i}", "Capsules3D:radii") for i in range(4))
    outline = np.array(col("/world/target", "LineStrips3D:strips")[0][0])
    assert np.ptp(outline[:, 0]) == pytest.approx(env.physics.spec.beam_length)


@pytest.mark.parametrize("n,k", [(8, 2), (8, 3), (8, 4), (10, 2)])
def test_the_scripted_team_lifts_the_beam_for_any_k(n, k):
    """`rollout --policy scripted` picks k lifters symmetric about the beam's centre (beam_lifters;
    the ring's evenly spaced indices tilt a 10-arm beam with k = 2)."""
    from avgm_arms.rollout import make_policy, run_episodes

    env = make_env("configs/colift_beam_8arms.yaml", n_arms=n, min_lifters=k)
    (ep,) = run_episodes(env, make_policy(env, "scripted"), 1)
    assert ep["success"] and ep["lone_lifts"] == 0
