"""Co-lift physics: the non-monotonic payoff arises from forces, gravity and contacts alone."""

import mujoco
import numpy as np
import pytest

from avgm_arms import make_env
from avgm_arms.config import ConfigError
from avgm_arms.envs.base import PhysicsError
from avgm_arms.envs.colift.scene import tip_lever
from conftest import IDLE, play, play_reached, spread

CASES = [(2, 2), (3, 2), (3, 3), (4, 3)]
ALL_PAIRS = [(n, k) for n in range(2, 9) for k in range(2, min(n, 5) + 1)]  # every supported (n_arms, k)


@pytest.mark.parametrize("n,k", CASES)
def test_weight_between_k_minus_1_and_k_arms(n, k):
    """The numbers: k-1 arms at the force limit fall short, k arms have a clear surplus."""
    env = make_env("colift", n_arms=n, min_lifters=k)
    spec, model = env.physics.spec, env.physics.model
    total_mass = model.body_subtreemass[env.physics.payload_body]
    weight = total_mass * -model.opt.gravity[2]
    capacity = spec.lift_force
    assert weight == pytest.approx((k - 0.5) * capacity, rel=1e-6)
    assert (k - 1) * capacity <= weight - 0.45 * capacity  # short by half an arm
    assert k * capacity >= weight + 0.45 * capacity  # half an arm to spare
    # k-1 adjacent lifters cannot tip the drum over its rim either (moments about the rim)
    r_b, r_h = spec.drum_radius, 0.05
    tip_moment = (k - 1) * capacity * r_b + tip_lever(n, k - 1) * capacity * r_h
    assert weight * r_b - tip_moment >= 0.2 * capacity * r_b  # restoring moment to spare


@pytest.mark.parametrize("n,k", CASES)
def test_k_minus_1_arms_cannot_lift_and_pay(n, k):
    env = make_env("colift", n_arms=n, min_lifters=k)
    ret, infos, terms = play(env, spread(n, k - 1), lift_steps=4)
    assert max(i["arm_0"]["payload_lift"] for i in infos) < 0.01
    assert not any(terms)
    assert ret < 0
    # every macro-step of a stalled lift costs each lifter about P
    lifter = f"arm_{spread(n, k - 1)[0]}"
    for info in infos[1:]:
        assert info[lifter]["energy"] == pytest.approx(env.cfg.penalty, rel=0.15)
        assert info[lifter]["lone_lift"]


@pytest.mark.parametrize("n,k", CASES)
def test_k_arms_lift_to_target_and_succeed(n, k):
    env = make_env("colift", n_arms=n, min_lifters=k)
    for lifters in (spread(n, k), list(range(k))):  # spread out and adjacent
        ret, infos, terms = play(env, lifters, lift_steps=3)
        last = infos[-1]["arm_0"]
        assert terms[-1] and last["success"]
        assert last["payload_lift"] >= env.cfg.target_height
        assert np.rad2deg(last["payload_tilt"]) < env.cfg.max_tilt_deg
        assert ret >= 0.5 * env.cfg.reward


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
def test_cooperation_pays_for_every_supported_k(n):
    for k in range(2, min(n, 5) + 1):
        env = make_env("colift", n_arms=n, min_lifters=k)
        ret, infos, terms = play(env, spread(n, k), lift_steps=2, seed=3)
        assert terms[-1], (n, k)
        assert ret >= 0.5 * env.cfg.reward, (n, k, ret)


@pytest.mark.parametrize("n,k", CASES)
def test_all_idle_costs_nothing_lifts_nothing(n, k):
    env = make_env("colift", n_arms=n, min_lifters=k)
    env.reset(seed=0)
    total = 0.0
    for _ in range(5):
        _, rew, _, _, info = env.step({a: IDLE for a in env.possible_agents})
        total += rew["arm_0"]
        assert info["arm_0"]["payload_lift"] < 1e-3
    assert -0.01 < total <= 0


def test_penalty_scales_the_energy():
    costs = []
    for p in (0.1, 0.6):
        env = make_env("colift", n_arms=2, penalty=p)
        _, infos, _ = play(env, [0], lift_steps=2)
        costs.append(infos[-1]["arm_0"]["energy"])
    assert costs[1] == pytest.approx(6 * costs[0], rel=1e-6)


def test_episode_truncates_at_max_steps():
    env = make_env("colift", n_arms=2, max_steps=3)
    env.reset(seed=0)
    for t in range(3):
        _, _, term, trunc, _ = env.step({a: IDLE for a in env.possible_agents})
    assert trunc["arm_0"] and not term["arm_0"] and env.agents == []


def test_payload_moves_only_through_physics():
    """No mocap, no equality constraints, and a free joint: contacts and gravity move the payload."""
    env = make_env("colift", n_arms=3)
    m = env.physics.model
    assert m.nmocap == 0 and m.neq == 0
    jnt = m.body_jntadr[env.physics.payload_body]
    assert m.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE
    assert m.opt.gravity[2] < 0


def test_instability_is_reported_not_observed():
    env = make_env("colift", n_arms=2)
    env.reset(seed=0)
    env.physics.data.qvel[:] = 1e12
    with pytest.raises(PhysicsError):
        env.step({a: IDLE for a in env.possible_agents})


@pytest.mark.parametrize("others", ["handle", "reaching", "released", "never"])
@pytest.mark.parametrize("n,k", ALL_PAIRS)
def test_k_of_n_whatever_the_others_do(n, k, others):
    """k lifters succeed and k-1 fail and pay, the other arms on their handles (idle or reaching) or retracted."""
    env = make_env("colift", n_arms=n, min_lifters=k)
    for count in (k, k - 1):
        lifters = spread(n, count)
        ret, infos, terms, at_lift = play_reached(env, lifters, others, lift_steps=3)
        idle = np.setdiff1d(np.arange(n), lifters)
        assert at_lift[lifters].all(), (n, k, count)
        assert at_lift[idle].all() if others in ("handle", "reaching") else not at_lift[idle].any(), (n, k, count)
        if count == k:
            assert terms[-1] and infos[-1]["arm_0"]["success"], (n, k, others)
            assert ret > 0, (n, k, others, ret)
        else:
            assert not any(terms), (n, k, others)
            assert max(i["arm_0"]["payload_lift"] for i in infos) < 0.01
            assert ret < 0, (n, k, others, ret)


@pytest.mark.parametrize("n,k", CASES)
def test_held_out_k_of_n_with_every_arm_on_its_handle(n, k):
    """The issue's held-out check, over four seeds: every arm reached, k lift (any k), the rest idle."""
    env = make_env("colift", n_arms=n, min_lifters=k)
    for seed in range(4):
        for lifters in (spread(n, k), list(range(n - k, n))):
            _, _, terms, at_lift = play_reached(env, lifters, "handle", lift_steps=3, seed=seed)
            assert at_lift.all() and terms[-1], (n, k, seed, lifters)
        _, infos, terms, _ = play_reached(env, spread(n, k - 1), "handle", lift_steps=3, seed=seed)
        assert not any(terms) and max(i["arm_0"]["payload_lift"] for i in infos) < 0.01, (n, k, seed)


@pytest.mark.parametrize("n,k", [(3, 2), (8, 2), (8, 5)])
def test_an_arm_on_its_handle_that_does_not_lift_presses_lightly_and_costs_about_nothing(n, k):
    """The lift drive pushes down with at most press_force; idling on a handle costs about 0."""
    env = make_env("colift", n_arms=n, min_lifters=k)
    m, ph = env.physics.model, env.physics
    assert np.allclose(m.actuator_forcerange[ph.act_ids[:, 1]], [-env.cfg.press_force, env.cfg.lift_force])
    assert (n - k) * env.cfg.press_force < env.cfg.weight_margin * env.cfg.lift_force
    lifters = spread(n, k)
    _, infos, terms, _ = play_reached(env, lifters, "handle", lift_steps=1)
    assert terms == [True]
    for i in np.setdiff1d(np.arange(n), lifters):
        assert infos[0][f"arm_{i}"]["energy"] < 0.01 * env.cfg.penalty


def test_press_force_that_could_hold_the_payload_down_is_refused():
    with pytest.raises(ConfigError, match="press_force"):
        make_env("colift", n_arms=8, min_lifters=2, press_force=2.0)
