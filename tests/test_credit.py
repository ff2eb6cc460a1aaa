"""QPD's integrated gradients and Shapley counterfactual credits on hand-built critics whose answers are
worked out by hand (or with plain loops over episodes, steps and agents), and the two learners'
TD targets and credit regressions on a small batch."""

import itertools
import math

import pytest
import torch
from torch import nn

from avgm_arms.buffer import EpisodeBatch
from avgm_arms.envs.base import EnvInfo
from avgm_arms.learners import ALGOS
from avgm_arms.modules.credit import MultiChannelCritic, integrated_gradients, shapley_masks, shapley_values
from avgm_arms.run import resolve_config

GAMMA = 0.9


def info(n=2, a=3, obs=2, limit=3):
    return EnvInfo(n, a, obs, 2, 2, limit, tuple(f"a{i}" for i in range(a)), 0, lazy_action=1)


def learner(algo, inf, **opts):
    torch.manual_seed(0)
    cfg = resolve_config({"algo": algo, "env": {"task": "matrix"}, algo: opts,
                          "train": {"gamma": GAMMA, "target_update_interval": 1000}})
    return ALGOS[algo](inf, cfg)


def batch(inf, seed=0):
    """Two episodes: 3 steps ending in termination; 2 steps, truncated, then a padded step."""
    g = torch.Generator().manual_seed(seed)
    b, t, n = 2, inf.episode_limit, inf.n_agents
    return EpisodeBatch(
        obs=torch.randn(b, t + 1, n, inf.obs_dim, generator=g),
        state=torch.randn(b, t + 1, inf.state_dim, generator=g),
        visible=~torch.eye(n, dtype=torch.bool).expand(b, t + 1, n, n),
        relative=torch.zeros(b, t + 1, n, n, inf.rel_dim),
        actions=torch.randint(inf.n_actions, (b, t, n), generator=g),
        reward=torch.randn(b, t, generator=g),
        terminated=torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]),
        mask=torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0]]),
    )


class HandCritic(nn.Module):
    """Q(x) = sum_if a_if x_if + c x_{0,0} x_{1,0}: linear in every feature plus a bilinear coupling of
    agent 0's and agent 1's first features. Integrated gradients of it are exact with the midpoint rule."""

    def __init__(self, a: torch.Tensor, c: float):
        super().__init__()
        self.register_buffer("a", a)
        self.c = c

    def forward(self, x):
        return (x * self.a).sum((-1, -2)) + self.c * x[..., 0, 0] * x[..., 1, 0]


def hand_ig(critic: HandCritic, x, base):
    """The exact integrated gradients of HandCritic from base to x (N, F), per agent, by hand:
    linear part a_i . (x_i - b_i); bilinear part c (x_i0 - b_i0) (x_j0 + b_j0) / 2 for the pair (i, j)."""
    lin = (critic.a * (x - base)).sum(-1)
    pair = torch.zeros(x.shape[0])
    pair[0] = critic.c * (x[0, 0] - base[0, 0]) * (x[1, 0] + base[1, 0]) / 2
    pair[1] = critic.c * (x[1, 0] - base[1, 0]) * (x[0, 0] + base[0, 0]) / 2
    return lin + pair


# -- integrated gradients --------------------------------------------------------------------------
def test_integrated_gradients_of_a_bilinear_game_split_by_hand():
    """Q = c x1 x2 from the baseline (b1, b2): IG_1 = c (x1 - b1)(x2 + b2) / 2, IG_2 = c (x2 - b2)(x1 + b1) / 2
    (midpoint: exact); the right Riemann sum from a zero baseline gives each c x1 x2 (S + 1) / (2 S)."""
    q = lambda x: 3.0 * x[..., 0, 0] * x[..., 1, 0]  # noqa: E731
    x, base = torch.tensor([[2.0], [-1.5]]), torch.tensor([[0.5], [1.0]])
    ig = integrated_gradients(q, x, base, 4, "midpoint")
    assert ig.tolist() == pytest.approx([3.0 * 1.5 * (-0.5) / 2, 3.0 * (-2.5) * 2.5 / 2])
    assert ig.sum().item() == pytest.approx((q(x) - q(base)).item())
    for s in (1, 4, 10):
        right = integrated_gradients(q, x, torch.zeros_like(x), s, "right")
        assert right.tolist() == pytest.approx([3.0 * 2.0 * -1.5 * (s + 1) / (2 * s)] * 2)


def test_integrated_gradients_of_an_additive_critic_are_each_agents_own_change():
    """Q = sum_i f_i(x_i): agent i's credit is f_i(x_i) - f_i(x'_i) whatever the others do."""
    w = torch.tensor([[1.0, -2.0], [0.5, 3.0], [-1.0, 0.25]])
    f = lambda x: torch.sin(x * w).sum(-1)  # noqa: E731  (..., N)
    x, base = torch.tensor([[0.3, -0.7], [1.1, 0.2], [-0.4, 0.9]]), torch.tensor([[0.1, 0.1], [-0.2, 0.0], [0.5, -0.3]])
    ig = integrated_gradients(lambda p: f(p).sum(-1), x, base, 400, "midpoint")
    assert ig.tolist() == pytest.approx((f(x) - f(base)).tolist(), abs=1e-5)


def test_integrated_gradients_are_complete_on_the_multi_channel_critic():
    """sum_i IG_i = Q_tot(x) - Q_tot(baseline) on a random critic, batched over leading axes; the error
    shrinks as the number of points grows (it is a Riemann sum)."""
    torch.manual_seed(0)
    critic = MultiChannelCritic(3, 5, embed=16)
    x, base = torch.randn(4, 2, 3, 5), torch.randn(4, 2, 3, 5)
    gap = critic(x) - critic(base)
    err = [(integrated_gradients(critic, x, base, s).sum(-1) - gap).abs().max().item() for s in (4, 64, 1024)]
    assert err[2] < 2e-3 * gap.abs().max().item() + 1e-4 and err[2] < err[0]


def test_additive_critic_option_is_additive():
    """system_layers=0 with concat: Q_tot = sum_i w_i . h(x_i) + b (the authors' code), so an agent's
    change moves Q_tot by the same amount whatever the others do."""
    torch.manual_seed(0)
    critic = MultiChannelCritic(2, 3, embed=8, system_layers=0)
    a, b, c, d = (torch.randn(3) for _ in range(4))
    q = lambda u, v: critic(torch.stack([u, v])).item()  # noqa: E731
    assert q(a, c) - q(b, c) == pytest.approx(q(a, d) - q(b, d), abs=1e-5)
    deep = MultiChannelCritic(2, 3, embed=8, system_layers=1)
    qd = lambda u, v: deep(torch.stack([u, v])).item()  # noqa: E731
    assert qd(a, c) - qd(b, c) != pytest.approx(qd(a, d) - qd(b, d), abs=1e-5)


# -- the QPD learner -------------------------------------------------------------------------------
def point(bt: EpisodeBatch, b: int, t: int, n_actions: int):
    """The critic's input at step t of episode b: observations and action one-hots (zero after the end)."""
    end = int(bt.mask[b].sum())
    onehot = torch.zeros(bt.obs.shape[2], n_actions)
    if t < end:
        onehot[torch.arange(onehot.shape[0]), bt.actions[b, t]] = 1.0
    return torch.cat([bt.obs[b, t], onehot], -1)


def hand_critics(inf):
    g = torch.Generator().manual_seed(5)
    online = HandCritic(torch.randn(inf.n_agents, inf.obs_dim + inf.n_actions, generator=g), 1.5)
    target = HandCritic(torch.randn(inf.n_agents, inf.obs_dim + inf.n_actions, generator=g), -0.7)
    return online, target


def test_qpd_trajectory_credits_sum_to_the_path_by_hand():
    """Along the episode: credit_i(t) = sum_{k >= t} IG_i(x_{k+1} -> x_k), the last segment ending at the point
    after the last step (its observation, no action); the credits add up to Q(x_t) - Q(x_L)."""
    inf = info()
    lrn = learner("qpd", inf, ig_steps=3, rule="midpoint")
    online, _ = hand_critics(inf)
    lrn.nets["critic"] = online
    bt = batch(inf)
    got = lrn.credits(lrn.critic_inputs(bt), bt)
    for b in range(2):
        end = int(bt.mask[b].sum())
        for t in range(end):
            want = sum(hand_ig(online, point(bt, b, k, inf.n_actions), point(bt, b, k + 1, inf.n_actions))
                       for k in range(t, end))
            assert got[b, t].tolist() == pytest.approx(want.tolist(), abs=1e-5), (b, t)
            gap = online(point(bt, b, t, inf.n_actions)) - online(point(bt, b, end, inf.n_actions))
            assert got[b, t].sum().item() == pytest.approx(gap.item(), abs=1e-5)


def test_qpd_straight_credits_from_a_zero_baseline():
    inf = info()
    lrn = learner("qpd", inf, path="straight", ig_steps=2, rule="midpoint")
    online, _ = hand_critics(inf)
    lrn.nets["critic"] = online
    bt = batch(inf)
    got = lrn.credits(lrn.critic_inputs(bt), bt)
    for b, t in [(0, 0), (0, 2), (1, 1)]:
        x = point(bt, b, t, inf.n_actions)
        assert got[b, t].tolist() == pytest.approx(hand_ig(online, x, torch.zeros_like(x)).tolist(), abs=1e-5)


@pytest.mark.parametrize("path", ["trajectory", "straight"])
def test_qpd_credits_on_the_multi_channel_critic_are_the_integral_over_its_inputs(path):
    """The learner integrates in the critic's first pre-activations (linear in x); the credits must equal
    integrated gradients over the inputs x themselves, per agent and step."""
    inf = info()
    lrn = learner("qpd", inf, path=path, ig_steps=3)
    bt = batch(inf)
    x = lrn.critic_inputs(bt)
    critic = lrn.nets["critic"]
    assert isinstance(critic, MultiChannelCritic)
    got = lrn.credits(x, bt)
    if path == "straight":
        want = integrated_gradients(critic, x[:, :-1], torch.zeros_like(x[:, :-1]), 3)
    else:
        seg = integrated_gradients(critic, x[:, :-1], x[:, 1:], 3) * bt.mask.unsqueeze(-1)
        want = seg.flip(1).cumsum(1).flip(1)
    assert torch.allclose(got, want, atol=1e-5), (got - want).abs().max()


def reference_losses(lrn, bt, online, target, credit_of):
    """The learner's TD and credit losses with plain loops: y = r + gamma (1 - term) Q^-(o', u'), u' the replayed
    next actions, the agents' greedy ones after the last step; (Q_i(u_i) - credit_i)^2 over real steps."""
    inf = lrn.info
    with torch.no_grad():
        q, _ = lrn.nets["agent"](lrn.agent_inputs(bt.obs))
    td, cr, steps = 0.0, 0.0, 0
    for b in range(2):
        end = int(bt.mask[b].sum())
        for t in range(end):
            if t + 1 < end:
                nxt = point(bt, b, t + 1, inf.n_actions)
            else:
                greedy = q[b, t + 1].argmax(-1)
                nxt = torch.cat([bt.obs[b, t + 1], torch.eye(inf.n_actions)[greedy]], -1)
            y = bt.reward[b, t] + GAMMA * (1 - bt.terminated[b, t]) * target(nxt)
            td += float((online(point(bt, b, t, inf.n_actions)) - y) ** 2)
            cr += sum(float((q[b, t, i, bt.actions[b, t, i]] - credit_of(b, t)[i]) ** 2) for i in range(inf.n_agents))
            steps += 1
    return td / steps, cr / (steps * inf.n_agents)


def test_qpd_update_losses_by_hand():
    inf = info()
    lrn = learner("qpd", inf, ig_steps=3, rule="midpoint")
    online, target = hand_critics(inf)
    lrn.nets["critic"], lrn.nets["target_critic"] = online, target
    bt = batch(inf)

    def credit_of(b, t):
        end = int(bt.mask[b].sum())
        return sum(hand_ig(online, point(bt, b, k, inf.n_actions), point(bt, b, k + 1, inf.n_actions))
                   for k in range(t, end))

    td, cr = reference_losses(lrn, bt, online, target, credit_of)
    stats = lrn.update(bt)
    assert stats["td_loss"] == pytest.approx(td, rel=1e-5)
    assert stats["credit_loss"] == pytest.approx(cr, rel=1e-5)


def test_qpd_terminal_point_is_trained_to_zero_only_where_the_episode_terminated():
    inf = info()
    lrn = learner("qpd", inf)
    online, _ = hand_critics(inf)
    bt = batch(inf)
    x = lrn.critic_inputs(bt)
    q_tot = online(x)
    # episode 0 terminated after 3 steps: its point 3; episode 1 was truncated: no term
    assert lrn.critic_extra_loss(q_tot, bt).item() == pytest.approx(float(online(point(bt, 0, 3, inf.n_actions)) ** 2))
    off = learner("qpd", inf, terminal_zero=False)
    assert off.critic_extra_loss(q_tot, bt).item() == 0.0


# -- checkpoint and resume, every task --------------------------------------------------------------
@pytest.mark.parametrize("algo", ["qpd", "shapley"])
def test_resume_matches_uninterrupted(tmp_path, algo):
    from avgm_arms.train import train
    from test_train import MATRIX, QUIET, rows, without_wall

    args = QUIET + [f"algo={algo}", "train.eval_interval=200", "train.checkpoint_interval=400"]
    full = train(MATRIX, args + ["env_steps=1200"], out=tmp_path / "full")
    train(MATRIX, args + ["env_steps=600"], out=tmp_path / "part")
    resumed = train(None, ["env_steps=1200"], resume=tmp_path / "part")
    assert rows(tmp_path / "part") == rows(tmp_path / "full")
    assert without_wall(resumed) == without_wall(full)


# -- Shapley counterfactual credits ---------------------------------------------------------------
def all_orders(n: int, lead=()):
    """keep masks (..., N!, N, 2, N) for every order of the agents: the exact Shapley value as a mean."""
    masks = []
    for order in itertools.permutations(range(n)):
        pos = torch.tensor([order.index(j) for j in range(n)])
        before = pos.unsqueeze(-1) > pos.unsqueeze(-2)
        masks.append(torch.stack([before | torch.eye(n, dtype=torch.bool), before], -2))
    return torch.stack(masks).expand(*lead, math.factorial(n), n, 2, n)


def coop_game(payoff, w, n_obs=1):
    """A critic valuing who cooperates (action 0): v = payoff[#cooperators] + sum_i w_i [i cooperates]; an
    agent playing the counterfactual (no action, or the lazy action 1) does not cooperate."""
    payoff, w = torch.tensor(payoff), torch.tensor(w)

    def fn(x):
        coop = x[..., n_obs]  # (..., N): the one-hot's first entry
        return payoff[coop.sum(-1).round().long()] + (coop * w).sum(-1)
    return fn


def test_shapley_two_agents_by_hand():
    """v(0) = 0, v({1}) = -2, v({2}) = 0.5, v({1, 2}) = 1 (w absorbs the asymmetry):
    phi_1 = (v1 - v0) / 2 + (v12 - v2) / 2 = -0.75, phi_2 = (v2 - v0) / 2 + (v12 - v1) / 2 = 1.75."""
    fn = coop_game([0.0, -1.0, 0.5], [-1.0, 1.5])  # v({1}) = -1 - 1, v({2}) = -1 + 1.5, v({1, 2}) = 0.5 - 1 + 1.5
    obs, actions = torch.zeros(2, 1), torch.tensor([0, 0])
    for cf in (torch.tensor([-1, -1]), torch.tensor([1, 1])):  # no action, or the lazy action
        phi = shapley_values(fn, obs, actions, cf, 3, all_orders(2))
        assert phi.tolist() == pytest.approx([-0.75, 1.75])
    # an agent that did not cooperate contributes nothing in this game, the other gets v({i}) - v(0)
    phi = shapley_values(fn, obs, torch.tensor([0, 2]), torch.tensor([-1, -1]), 3, all_orders(2))
    assert phi.tolist() == pytest.approx([-2.0, 0.0])


def test_shapley_three_agents_by_hand():
    """k = 2 of 3 (payoff 0, -2, 1, 1 by number of cooperators) plus w_i: the symmetric part gives each
    (1/3) (-2) + 2 (1/6) (3) + (1/3) 0 = 1/3, so phi = w + 1/3."""
    w = [0.3, -0.1, 0.5]
    fn = coop_game([0.0, -2.0, 1.0, 1.0], w)
    phi = shapley_values(fn, torch.zeros(3, 1), torch.tensor([0, 0, 0]), torch.tensor([-1, -1, -1]), 4, all_orders(3))
    assert phi.tolist() == pytest.approx([x + 1 / 3 for x in w])
    # agent 2 lazy: it adds nothing; agents 0 and 1 split v({0, 1}) - v(0) = 1 + 0.2 with their own w
    phi = shapley_values(fn, torch.zeros(3, 1), torch.tensor([0, 0, 2]), torch.tensor([-1, -1, -1]), 4, all_orders(3))
    assert phi.tolist() == pytest.approx([0.5 * (-2.0 + 0.3) + 0.5 * (1.2 - (-2.1)), 0.5 * (-2.1) + 0.5 * (1.2 + 1.7), 0.0])


def test_monte_carlo_shapley_converges_to_the_exact_values():
    """Random orders (batched over 400 rows) estimate the exact values without bias; the error shrinks
    about as 1 / sqrt(M), and every sample keeps efficiency: sum_i phi_i = v(N) - v(0) exactly."""
    w = [0.3, -0.1, 0.5]
    fn = coop_game([0.0, -2.0, 1.0, 1.0], w)
    exact = torch.tensor([x + 1 / 3 for x in w])
    rows = 400
    obs, act, cf = torch.zeros(rows, 3, 1), torch.zeros(rows, 3, dtype=torch.long), torch.full((rows, 3), -1)
    err = {}
    for m in (4, 64, 1024):
        keep = shapley_masks((rows,), 3, m, torch.Generator().manual_seed(m))
        phi = shapley_values(fn, obs, act, cf, 4, keep)
        assert phi.sum(-1).tolist() == pytest.approx([1.0 + sum(w)] * rows)
        err[m] = (phi - exact).abs().mean().item()
    # one marginal has standard deviation 1.94 here, so the mean error is about 0.8 * 1.94 / sqrt(M)
    assert err[1024] < 0.07 and err[4] / err[64] > 2.5 and err[64] / err[1024] > 2.5
    assert (phi.mean(0) - exact).abs().max() < 0.01  # unbiased: the mean over rows is close already


def test_shapley_coalition_sizes_follow_the_shapley_weights():
    """In random orders, the coalition S before agent i has each size 0..N-1 with probability 1/N (the
    authors' code samples 1..N-1 others to drop, so it never sees S = all others)."""
    keep = shapley_masks((), 4, 20000, torch.Generator().manual_seed(0))  # (M, N, 2, N)
    size = keep[:, :, 1].sum(-1)  # |S| per sample and agent
    freq = torch.stack([(size == k).float().mean() for k in range(4)])
    assert freq.tolist() == pytest.approx([0.25] * 4, abs=0.01)
    assert not keep[:, :, 1][:, torch.arange(4), torch.arange(4)].any()  # i is never in its own S
    assert keep[:, :, 0][:, torch.arange(4), torch.arange(4)].all()


def test_shapley_efficiency_on_a_random_critic():
    torch.manual_seed(0)
    critic = MultiChannelCritic(3, 2 + 4, embed=8)
    obs, act = torch.randn(5, 3, 2), torch.randint(4, (5, 3))
    phi = shapley_values(critic, obs, act, torch.full_like(act, -1), 4,
                         shapley_masks((5,), 3, 3, torch.Generator().manual_seed(1)))
    full = critic(torch.cat([obs, torch.nn.functional.one_hot(act, 4).float()], -1))
    none = critic(torch.cat([obs, torch.zeros(5, 3, 4)], -1))
    assert phi.sum(-1).tolist() == pytest.approx((full - none).tolist(), abs=1e-5)


class ObsActCritic(nn.Module):
    """Q(x) = sum_i (1 + o_i0) g_i . onehot(u_i) + h . o: an action's worth scales with the agent's observation,
    and no coalition changes an agent's marginal, so Monte Carlo Shapley credits are exact."""

    def __init__(self, g: torch.Tensor, h: torch.Tensor, n_obs: int):
        super().__init__()
        self.g, self.h, self.n_obs = g, h, n_obs

    def forward(self, x):
        o, a = x[..., :self.n_obs], x[..., self.n_obs:]
        return ((1 + o[..., 0]) * (a * self.g).sum(-1)).sum(-1) + (o * self.h).sum((-1, -2))


@pytest.mark.parametrize("counterfactual", ["none", "lazy"])
def test_shapley_update_losses_by_hand(counterfactual):
    """credit_i = (1 + o_i0) (g_i[u_i] - g_i[c]) at the replayed step's observation; TD and credit losses checked
    with loops."""
    inf = info()
    lrn = learner("shapley", inf, counterfactual=counterfactual, samples=2)
    g = torch.Generator().manual_seed(3)
    o = inf.obs_dim
    online, target = (ObsActCritic(torch.randn(inf.n_agents, inf.n_actions, generator=g),
                                   torch.randn(inf.n_agents, o, generator=g), o) for _ in range(2))
    lrn.nets["critic"], lrn.nets["target_critic"] = online, target
    bt = batch(inf)

    def credit_of(b, t):
        a, scale = bt.actions[b, t], 1 + bt.obs[b, t, :, 0]
        gain = online.g[torch.arange(inf.n_agents), a]
        return scale * (gain - (online.g[:, inf.lazy_action] if counterfactual == "lazy" else 0.0))

    td, cr = reference_losses(lrn, bt, online, target, credit_of)
    stats = lrn.update(bt)
    assert stats["td_loss"] == pytest.approx(td, rel=1e-5)
    assert stats["credit_loss"] == pytest.approx(cr, rel=1e-5)


@pytest.mark.parametrize("merge,layers", [("concat", 1), ("concat", 0), ("add", 1), ("add", 2)])
def test_the_critics_coalition_shortcut_is_its_forward_on_every_coalition(merge, layers):
    torch.manual_seed(0)
    critic = MultiChannelCritic(3, 2 + 4, embed=8, merge=merge, system_layers=layers)
    obs, act, cf = torch.randn(5, 2, 3, 2), torch.randint(4, (5, 2, 3)), torch.tensor([-1, 1, -1]).expand(5, 2, 3)
    keep = shapley_masks((5, 2), 3, 4, torch.Generator().manual_seed(1))
    fast = shapley_values(critic, obs, act, cf, 4, keep)
    slow = shapley_values(lambda x: critic(x), obs, act, cf, 4, keep)  # a plain function: every coalition's input
    torch.testing.assert_close(fast, slow, rtol=1e-5, atol=1e-6)
    assert slow.abs().max() > 1e-3  # not all zero


# -- every task, through train, eval, record and transfer ------------------------------------------
SMALL = ["train.progress=false", "train.n_envs=2", "train.batch_size=2", "train.learning_starts=2",
         "train.eval_episodes=2"]


@pytest.mark.parametrize("algo,config,extra,other", [  # each algorithm on co-lift, a grid task and a matrix game
    ("qpd", "configs/colift_2arms.yaml", ["env_steps=20", "env.max_steps=4", "env.substeps=40"], ["env.n_arms=3"]),
    ("shapley", "configs/colift_beam_4arms.yaml", ["env_steps=20", "env.max_steps=4", "env.substeps=40"], []),
    ("shapley", "configs/grid_lift.yaml", ["env_steps=60", "env.max_steps=20"], []),
    ("qpd", "configs/grid_pursuit.yaml", ["env_steps=60", "env.max_steps=20"], []),
    ("qpd", "configs/matrix_k2of3.yaml", ["env_steps=40"], ["env.n_agents=4", "env.min_cooperators=2"]),
    ("shapley", "configs/matrix_k2of3.yaml", ["env_steps=40"], ["env.n_agents=4", "env.min_cooperators=2"]),
])
def test_trains_evaluates_records_and_transfers_on_every_task(tmp_path, capsys, algo, config, extra, other):
    import json

    from avgm_arms.cli import main

    pytest.importorskip("mujoco")
    run = tmp_path / "run"
    assert main(["train", config, f"algo={algo}", *SMALL, *extra, "--out", str(run)]) == 0
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "2", *other]) == 0
    ev = json.loads(capsys.readouterr().out)
    assert ev["episodes"] == 2 and 0.0 <= ev["success_rate"] <= 1.0
    assert main(["record", str(run), "--out", str(tmp_path / "one.rrd"), *other]) == 0
    assert (tmp_path / "one.rrd").is_file()
