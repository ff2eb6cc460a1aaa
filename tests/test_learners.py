"""Learner pieces: greedy marginal contribution, mixers, masking, shapes; every registered algorithm."""

import copy

import pytest
import torch

from avgm_arms.buffer import EpisodeBatch
from avgm_arms.envs.base import EnvInfo
from avgm_arms.learners import ALGOS, AVGMLearner
from avgm_arms.modules import ActionEncoder, greedy_marginal, select_neighbours
from avgm_arms.modules.avgm import candidate_actions, neighbour_actions, neighbour_relative, straight_through
from avgm_arms.modules.mixers import QMixer, QPLEXMixer, VDNMixer
from avgm_arms.run import resolve_config


def info(n=3, a=4, obs=6, state=5, rel=3, limit=5):
    return EnvInfo(n, a, obs, state, rel, limit, tuple(f"a{i}" for i in range(a)), 0)


def run_cfg(algo="avgm", **sections):
    return resolve_config({"algo": algo, "env": {"task": "matrix"}, **sections})


def random_batch(inf: EnvInfo, b=4, lengths=(5, 3, 1, 4), visible=None, seed=0):
    g = torch.Generator().manual_seed(seed)
    t, n = inf.episode_limit, inf.n_agents
    mask = torch.zeros(b, t)
    for i, ln in enumerate(lengths):
        mask[i, :ln] = 1
    term = torch.zeros(b, t)
    for i, ln in enumerate(lengths):
        term[i, ln - 1] = float(ln < t)
    vis = torch.rand(b, t + 1, n, n, generator=g) < 0.5 if visible is None else visible
    vis = vis & ~torch.eye(n, dtype=torch.bool)
    return EpisodeBatch(
        obs=torch.randn(b, t + 1, n, inf.obs_dim, generator=g),
        state=torch.randn(b, t + 1, inf.state_dim, generator=g),
        visible=vis,
        relative=torch.randn(b, t + 1, n, n, inf.rel_dim, generator=g),
        actions=torch.randint(inf.n_actions, (b, t, n), generator=g),
        reward=torch.randn(b, t, generator=g),
        terminated=term,
        mask=mask,
        latent=torch.randint(2, (b, 1), generator=g).expand(b, t),  # an episode latent (MAVEN's z)
    )


# -- greedy marginal contribution (Eq. 10) -----------------------------------------------------------
def test_greedy_marginal_hand_built_table():
    # Z = 3 categories (rows) x A = 3 actions (cols); action 0 cooperates.
    q_coll = torch.tensor([[-1.0, 0.0, 0.1],    # z0: the other is lazy
                           [2.0, -0.5, -0.4],   # z1: the other cooperates  <- z*, a* = (1, 0)
                           [5.0, 9.0, 9.0]])    # z2: never emitted by the encoder
    q_alone = torch.tensor([-0.6, 0.3, 0.2])  # lazy action a_l = 1
    lazy = q_alone.argmax(-1)
    allowed = torch.tensor([True, True, False])
    phi, z_star = greedy_marginal(q_coll, lazy, allowed)
    assert int(z_star) == 1
    torch.testing.assert_close(phi, torch.tensor([2.5, 0.0, 0.1]))
    assert int(phi.argmax()) == 0  # the policy's target prefers cooperating
    # without the usage mask the untrained row wins and cooperation looks worthless
    phi_all, z_all = greedy_marginal(q_coll, lazy, None)
    assert int(z_all) == 2 and phi_all[0] < 0
    # the same search restricted by per-row candidate indices (repeats allowed)
    phi_c, z_c = greedy_marginal(q_coll, lazy, candidates=torch.tensor([0, 1, 1]))
    assert int(z_c) == 1 and phi_c.equal(phi)
    # batched: leading dims pass through, one evaluation for all Z
    batch = q_coll.expand(2, 3, 3, 3)
    phi_b, z_b = greedy_marginal(batch, lazy.expand(2, 3), allowed)
    assert phi_b.shape == (2, 3, 3) and (z_b == 1).all()


# -- mixers ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("mixer_cls", [VDNMixer, QMixer])
def test_mixer_monotonic(mixer_cls):
    torch.manual_seed(0)
    mixer = mixer_cls(4, 7)
    qs = torch.randn(8, 5, 4, requires_grad=True)
    states = torch.randn(8, 5, 7)
    q_tot = mixer(qs, states)
    assert q_tot.shape == (8, 5)
    (grad,) = torch.autograd.grad(q_tot.sum(), qs)
    assert (grad >= 0).all() and (grad > 0).any()


def test_qplex_greedy_action_is_agents_greedy():
    torch.manual_seed(0)
    n, a = 3, 4
    mixer = QPLEXMixer(n, 6, a)
    q = torch.randn(2, 5, n, a)
    states = torch.randn(2, 5, 6)
    max_q, greedy = q.max(-1)
    onehot = torch.nn.functional.one_hot(greedy, a).float()
    best = mixer(max_q, states, max_qs=max_q, actions=onehot)
    other = (greedy + 1) % a
    worse = mixer(q.gather(-1, other[..., None]).squeeze(-1), states, max_qs=max_q,
                  actions=torch.nn.functional.one_hot(other, a).float())
    assert (best >= worse).all()


# -- masking and shapes ----------------------------------------------------------------------------
def test_masked_mean_ignores_padding():
    from avgm_arms.learners.base import Learner

    x = torch.tensor([[1.0, 2.0, 100.0], [3.0, -50.0, 7.0]])
    mask = torch.tensor([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    assert Learner.masked_mean(x, mask).item() == pytest.approx(2.0)
    per_agent = torch.stack([x, 2 * x], -1)  # (B, T, N) broadcasts the (B, T) mask
    assert Learner.masked_mean(per_agent, mask).item() == pytest.approx(3.0)


@pytest.mark.parametrize("algo", list(ALGOS))
def test_padding_does_not_change_the_update(algo):
    inf = info()
    torch.manual_seed(0)
    learner = ALGOS[algo](inf, run_cfg(algo))
    twin = copy.deepcopy(learner)
    batch = random_batch(inf)
    noisy = copy.deepcopy(batch)
    pad = noisy.mask == 0  # (B, T): garbage everywhere after each episode's end
    noisy.reward[pad] = 1e3
    noisy.actions[pad] = inf.n_actions - 1
    noisy.obs[:, 1:][pad] += 1e2  # observations after each episode's last next-observation
    noisy.visible[:, 1:][pad] = ~noisy.visible[:, 1:][pad]
    stats_a = learner.update(batch)
    stats_b = twin.update(noisy)
    for k in stats_a:
        if k != "grad_norm":
            assert stats_a[k] == pytest.approx(stats_b[k], rel=1e-4, abs=1e-6), k


@pytest.mark.parametrize("algo", list(ALGOS))
@pytest.mark.parametrize("rnn", [False, True])
def test_update_shapes_and_learning_signal(algo, rnn):
    inf = info(n=3)
    torch.manual_seed(1)
    learner = ALGOS[algo](inf, run_cfg(algo, model={"rnn": rnn, "agent_id": True}))
    before = {k: v.clone() for k, v in learner.nets.state_dict().items()}
    stats = learner.update(random_batch(inf))
    assert set(stats) == set(learner.loss_names)
    assert all(torch.isfinite(torch.tensor(v)) for v in stats.values())
    changed = [k for k, v in learner.nets.state_dict().items() if not torch.equal(v, before[k])]
    assert any(not k.startswith("target_") for k in changed)
    assert not any(k.startswith("target_") for k in changed)  # targets move only on sync
    obs = torch.randn(5, inf.n_agents, inf.obs_dim)
    gen = torch.Generator().manual_seed(0)
    latent = learner.draw_latents(torch.zeros(5, inf.state_dim), True, gen)  # None but for MAVEN
    acts, hidden = learner.act(obs, learner.init_hidden(5), 0.0, gen, **({} if latent is None else {"latent": latent}))
    assert acts.shape == (5, inf.n_agents) and acts.dtype == torch.long
    assert (hidden is not None) == rnn


def test_target_sync_interval():
    inf = info()
    learner = ALGOS["qmix"](inf, run_cfg("qmix", train={"target_update_interval": 2}))
    learner.update(random_batch(inf))
    agent, target = learner.nets["agent"], learner.nets["target_agent"]
    assert not all(torch.equal(p, q) for p, q in zip(agent.parameters(), target.parameters()))
    learner.update(random_batch(inf, seed=1))
    assert all(torch.equal(p, q) for p, q in zip(agent.parameters(), target.parameters()))


@pytest.mark.parametrize("n", [2, 3, 6])
def test_encoder_with_varying_visible_agents(n):
    """0, some or all neighbours visible: valid categories, a neighbour mask, M_i counts."""
    b, t, d, a, k = 2, 3, 3, 5, 4
    visible = torch.zeros(b, t, n, n, dtype=torch.bool)
    visible[0, 1, 0, 1] = True  # one agent sees one other
    visible[1] = ~torch.eye(n, dtype=torch.bool)  # everyone sees everyone
    relative = torch.randn(b, t, n, n, d)
    idx, valid, m = select_neighbours(visible, relative, k, "visible")
    kk = min(k, n - 1)
    assert idx.shape == valid.shape == (b, t, n, kk) and m.shape == (b, t, n)
    assert m[0, 0].sum() == 0 and m[0, 1, 0] == 1 and (m[1] == n - 1).all()
    assert valid.sum(-1).equal(m.clamp(max=kk))
    # the k nearest are kept: distances of the chosen ones are the smallest
    dist = relative.norm(dim=-1).masked_fill(~visible, float("inf"))
    chosen = dist.gather(-1, idx)[1]
    assert (chosen.max(-1).values <= dist[1].sort(-1).values[..., kk - 1] + 1e-6).all()
    actions = torch.randint(a, (b, t, n))
    rel, act = neighbour_relative(idx, relative), neighbour_actions(idx, actions)
    assert rel.shape == (b, t, n, kk, d) and act.shape == (b, t, n, kk)
    assert act[1, 0, 0, 0] == actions[1, 0, idx[1, 0, 0, 0]]
    enc = ActionEncoder(7, d, a, z_dim=8)
    logits = enc(torch.randn(b, t, n, 7), rel, act, valid)
    assert logits.shape == (b, t, n, 8) and torch.isfinite(logits).all()
    # an agent that sees nobody gets the same category whatever the others do
    other = enc(torch.zeros(b, t, n, 7), rel, (act + 1) % a, valid)
    same = enc(torch.zeros(b, t, n, 7), rel, act, valid)
    torch.testing.assert_close(other[0, 0], same[0, 0])
    one_hot, index = straight_through(logits)
    torch.testing.assert_close(one_hot.detach(), torch.nn.functional.one_hot(index, 8).float())
    assert index.equal(logits.argmax(-1)) and one_hot.requires_grad
    # "all" ignores visibility, "half_visible" keeps a subset of the visible ones
    _, valid_all, m_all = select_neighbours(visible, relative, k, "all")
    assert valid_all.all() and (m_all == n - 1).all()
    _, valid_half, m_half = select_neighbours(visible, relative, k, "half_visible", torch.Generator().manual_seed(0))
    assert (valid_half <= valid).all() and m_half.equal(m)


def test_straight_through_gradient_is_the_softmax_gradient():
    logits = torch.randn(6, 8, requires_grad=True)
    weights = torch.randn(8)
    (grad_st,) = torch.autograd.grad((straight_through(logits)[0] * weights).sum(), logits)
    (grad_soft,) = torch.autograd.grad((torch.softmax(logits, -1) * weights).sum(), logits)
    torch.testing.assert_close(grad_st, grad_soft)


@pytest.mark.parametrize("sample_z", [False, True])
def test_critic_sees_the_argmax_category(sample_z):
    """The reward model trains on the straight-through one-hot (a Gumbel sample with sample_z);
    the critic always gets the argmax."""
    inf = info(n=2, a=4)
    learner = AVGMLearner(inf, run_cfg(avgm={"z_dim": 16, "sample_z": sample_z, "encoder_output": "categorical"}))
    logits = torch.randn(200, 16, generator=torch.Generator().manual_seed(0)).requires_grad_()
    z_st, z_idx = learner.categories(logits)
    assert z_idx.equal(logits.argmax(-1))
    sampled = z_st.detach().argmax(-1)
    assert sampled.equal(z_idx) != sample_z  # samples differ from the argmax on some rows


@pytest.mark.parametrize("alone_net", ["separate", "shared"])
def test_avgm_uses_q_alone_without_neighbours(alone_net):
    """Eq. 7: with nobody visible the TD prediction is Q_alone; Q_coll gets no gradient. Q_alone is
    its own network (the paper's theta_2) or, shared, the trunk's own head."""
    inf = info(n=2)
    learner = AVGMLearner(inf, run_cfg(avgm={"alone_net": alone_net}))
    batch = random_batch(inf, visible=torch.zeros(4, 6, 2, 2, dtype=torch.bool))
    learner.update(batch)
    state = learner.optimisers["critic"].state
    alone = learner.nets["alone" if alone_net == "separate" else "critic"]
    # the gradient of the last update reached only the Q_alone outputs
    assert state[learner.nets["coll_head"].out.weight]["square_avg"].abs().max() == 0
    assert state[alone.out.weight]["square_avg"].abs().max() > 0
    if alone_net == "separate":  # and not the trunk of Q_coll
        assert state[learner.nets["critic"].fc_in.weight]["square_avg"].abs().max() == 0
    # with everyone visible the Q_coll outputs learn too
    learner2 = AVGMLearner(inf, run_cfg(avgm={"alone_net": alone_net}))
    learner2.update(random_batch(inf, visible=torch.ones(4, 6, 2, 2, dtype=torch.bool)))
    state2 = learner2.optimisers["critic"].state
    assert state2[learner2.nets["coll_head"].out.weight]["square_avg"].abs().max() > 0


@pytest.mark.parametrize("credit", ["greedy", "actual", "none"])
@pytest.mark.parametrize("neighbours", ["visible", "all", "half_visible"])
def test_avgm_ablations_run(credit, neighbours):
    inf = info()
    learner = AVGMLearner(inf, run_cfg(avgm={"credit": credit, "neighbours": neighbours, "z_dim": 8}))
    stats = learner.update(random_batch(inf))
    assert all(torch.isfinite(torch.tensor(v)) for v in stats.values())


def test_replayed_tie_reaches_the_policy_target():
    """With an unbounded ``avgm.replayed_tie`` the policy target is phi at the replayed category, i.e.
    ``credit=actual``; with 0 it is the greedy search's (the learner passes the option through)."""
    inf = info()
    batch = random_batch(inf, visible=torch.ones(4, 6, 3, 3, dtype=torch.bool))
    losses = {}
    for name, opts in {"actual": {"credit": "actual"}, "tie": {"replayed_tie": 1e9}, "greedy": {}}.items():
        torch.manual_seed(0)
        learner = AVGMLearner(inf, run_cfg(avgm=opts))
        losses[name] = learner.update(batch)["policy_loss"]
    assert losses["tie"] == pytest.approx(losses["actual"], rel=1e-6)
    assert losses["greedy"] != pytest.approx(losses["actual"], rel=1e-3)
    with pytest.raises(ValueError, match="replayed_tie needs"):
        run_cfg(avgm={"replayed_tie": 0.1, "credit": "actual"})


def search_inputs(learner, inf):
    """A batch where everyone sees everyone, its agents' inputs x, relative features, neighbours
    (idx, valid) and random lazy actions (B, T, N) for the z* search."""
    batch = random_batch(inf, visible=torch.ones(4, 6, 3, 3, dtype=torch.bool))
    x = learner.agent_inputs(batch.obs[:, :-1])
    rel = batch.relative[:, :-1]
    idx, valid, _ = select_neighbours(batch.visible[:, :-1], rel, 4)
    lazy = torch.randint(inf.n_actions, (4, 5, 3), generator=torch.Generator().manual_seed(0))
    return batch, x, rel, idx, valid, lazy


def test_candidate_categories_are_what_the_encoder_emits():
    """z* may only take categories the encoder emits for this observation for the candidate
    neighbour actions (checked one candidate set at a time) and the replayed one."""
    inf = info(n=3, a=4)
    learner = AVGMLearner(inf, run_cfg(avgm={"z_dim": 16, "encoder_output": "categorical"}))
    batch, x, rel, idx, valid, lazy = search_inputs(learner, inf)
    z_replayed = learner.encode(x, idx, valid, rel, batch.actions).argmax(-1)
    cand = learner.candidate_categories(learner.attend(x, idx, valid, rel), idx, lazy, z_replayed)
    sets = candidate_actions(neighbour_actions(idx, lazy), 4)  # (B, T, N, C, K)
    assert cand.shape[-1] == sets.shape[-2] + 1 and cand[..., -1].equal(z_replayed)
    enc = learner.nets["encoder"]
    for c in range(sets.shape[-2]):  # one candidate set at a time, through the plain forward
        z = enc(x, neighbour_relative(idx, rel), sets[..., c, :], valid).argmax(-1)
        assert cand[..., c].equal(z)


def test_continuous_codes_and_their_search():
    """With a continuous encoder output the candidates are codes tanh(logits) (B, T, N, C, Z), the
    replayed code last, z* is the code of the candidate holding the largest Q_coll, and phi* is
    Q_coll there minus its value at a_l."""
    inf = info(n=3, a=4)
    learner = AVGMLearner(inf, run_cfg(avgm={"z_dim": 6, "encoder_output": "continuous"}))
    batch, x, rel, idx, valid, lazy = search_inputs(learner, inf)
    z_replayed = torch.tanh(learner.encode(x, idx, valid, rel, batch.actions))
    att = learner.attend(x, idx, valid, rel)
    cand = learner.candidate_categories(att, idx, lazy, z_replayed)
    sets = candidate_actions(neighbour_actions(idx, lazy), 4)
    assert cand.shape == (*sets.shape[:-2], sets.shape[-2] + 1, 6) and cand[..., -1, :].equal(z_replayed)
    enc = learner.nets["encoder"]
    torch.testing.assert_close(cand[..., 2, :], torch.tanh(enc(x, neighbour_relative(idx, rel), sets[..., 2, :], valid)))
    with torch.no_grad():
        feat, _ = learner.nets["critic"].features(x)
        phi, z_star = learner.search(feat, lazy, att, idx, z_replayed)
        head = learner.nets["coll_head"]
        q = torch.stack([head(feat, cand[..., c, :]) for c in range(cand.shape[-2])], -2)  # (B, T, N, C, A)
        best = q.amax(-1).argmax(-1)
        expected = cand.gather(-2, best[..., None, None].expand(*best.shape, 1, 6)).squeeze(-2)
        torch.testing.assert_close(z_star, expected)
        q_best = head(feat, expected)
        torch.testing.assert_close(phi, q_best - q_best.gather(-1, lazy.unsqueeze(-1)))
    with pytest.raises(ValueError, match="z_search 'candidates'"):
        run_cfg(avgm={"encoder_output": "continuous", "z_search": "usage"})


def test_explain_searches_z_among_the_candidate_categories():
    """A recording's z* comes from the same candidate set as training's (without a replayed one)."""
    inf = info(n=3, a=4)
    learner = AVGMLearner(inf, run_cfg(avgm={"z_dim": 16, "encoder_output": "categorical"}))
    learner.update(random_batch(inf))
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(5, 3, inf.obs_dim, generator=g)
    visible = ~torch.eye(3, dtype=torch.bool).expand(5, 3, 3)
    relative = torch.randn(5, 3, 3, inf.rel_dim, generator=g)
    out = learner.explain(obs, None, visible=visible, relative=relative)
    x = learner.agent_inputs(obs).unsqueeze(1)
    coll, alone = learner.critic_values("", x)
    idx, valid, _ = select_neighbours(visible.unsqueeze(1), relative.unsqueeze(1), 4)
    cand = learner.candidate_categories(learner.attend(x, idx, valid, relative.unsqueeze(1)), idx,
                                        alone.argmax(-1))[:, 0]  # (5, 3, C)
    assert (cand == out["z"].unsqueeze(-1)).any(-1).all()
    best = coll[:, 0].amax(-1).gather(-1, cand)  # max_a Q_coll at each candidate
    torch.testing.assert_close(coll[:, 0].amax(-1).gather(-1, out["z"].unsqueeze(-1)).squeeze(-1), best.amax(-1))
    # q_p is the executed policy whatever the search
    torch.testing.assert_close(learner.explain(obs, None)["q_p"], learner.nets["policy"](x)[0][:, 0])


def test_alone_td_adds_the_independent_q_alone_loss_on_its_rows():
    """alone_td=team adds (Q_alone - y_alone)^2 where M_i > 0 to the critic loss; all adds it on every
    row; off (the paper) adds nothing. Same init and batch: the critic steps differ exactly so."""
    inf = info()
    batch = random_batch(inf)

    def critic_step(mode):
        torch.manual_seed(0)
        lrn = AVGMLearner(inf, run_cfg(avgm={"alone_td": mode, "z_dim": 6}, train={"grad_norm_clip": 1e9}))
        params = [p for group in lrn.optimisers["critic"].param_groups for p in group["params"]]
        before = [p.detach().clone() for p in params]
        lrn.update(batch)
        return torch.cat([(p.detach() - b).flatten() for p, b in zip(params, before)])

    off, team, every = critic_step("off"), critic_step("team"), critic_step("all")
    assert not torch.allclose(off, team) and not torch.allclose(team, every) and not torch.allclose(off, every)


def test_epsilon_greedy_takes_the_argmax_and_explores_with_probability_epsilon():
    """epsilon 0: every argmax; epsilon 1: uniform actions (the argmax (A-1)/A of the time less);
    epsilon 0.25: about a quarter of the actions drawn, so 1 - 0.25 (A-1)/A still argmax."""
    learner = ALGOS["qmix"](info(n=3, a=4), run_cfg("qmix"))
    q = torch.zeros(500, 3, 4)
    q[..., 2] = 1.0  # action 2 is every agent's argmax
    gen = torch.Generator().manual_seed(0)
    assert (learner.epsilon_greedy(q, 0.0, gen) == 2).all()
    assert abs((learner.epsilon_greedy(q, 1.0, gen) == 2).float().mean().item() - 0.25) < 0.05
    assert abs((learner.epsilon_greedy(q, 0.25, gen) == 2).float().mean().item() - (1 - 0.25 * 3 / 4)) < 0.05


def test_large_tensors_are_not_mapped_on_their_own():
    """Training keeps freed memory in the allocator (``keep_freed_memory``): a tensor as large as AVGM's 8-
    and 12-agent search temporaries (128 MB) comes from the allocator's arena, whose freed pages the next
    update reuses, not from a mapping of its own (glibc's default above its threshold), which free unmaps and
    the next update faults in afresh (a fifth of an 8-agent update, a third of a 12-agent one)."""
    import ctypes

    from avgm_arms.learners.base import keep_freed_memory

    if not keep_freed_memory() or not hasattr(ctypes.CDLL(None), "mallinfo2"):
        pytest.skip("the C library has no mallopt or mallinfo2 (not glibc >= 2.33)")

    class MallInfo2(ctypes.Structure):  # glibc's struct mallinfo2, all size_t
        _fields_ = [(name, ctypes.c_size_t) for name in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                                            "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

    mallinfo2 = ctypes.CDLL(None).mallinfo2
    mallinfo2.restype = MallInfo2
    mapped = mallinfo2().hblkhd  # bytes in chunks mapped on their own
    big = torch.empty(2**25)
    assert mallinfo2().hblkhd - mapped < big.numel() * big.element_size()
