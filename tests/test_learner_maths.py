"""The learners' targets, weights and losses on small hand-built batches, computed here a second
time with plain loops and the paper's formulas: a sign flip or a swapped argument in a learner
changes its numbers and fails one of these."""

import copy

import pytest
import torch

from avgm_arms.buffer import EpisodeBatch
from avgm_arms.config import ConfigError
from avgm_arms.envs.base import EnvInfo
from avgm_arms.learners import ALGOS, AVGMLearner
from avgm_arms.learners.base import Learner
from avgm_arms.modules import ActionEncoder, greedy_marginal
from avgm_arms.modules.avgm import Attended, candidate_actions
from avgm_arms.run import resolve_config

GAMMA = 0.9


def info(n=3, a=3, obs=4, state=5, rel=2, limit=3):
    return EnvInfo(n, a, obs, state, rel, limit, tuple(f"a{i}" for i in range(a)), 0)


def learner(algo, inf, **sections):
    torch.manual_seed(0)
    train = {"gamma": GAMMA, "target_update_interval": 1000, **sections.pop("train", {})}
    cfg = resolve_config({"algo": algo, "env": {"task": "matrix"}, "train": train, **sections})
    return ALGOS[algo](inf, cfg)


def batch(inf, seed=0, visible=None):
    """Two episodes: one of 3 steps ending in termination, one of 2 steps (truncated, then padding)."""
    g = torch.Generator().manual_seed(seed)
    b, t, n = 2, inf.episode_limit, inf.n_agents
    vis = torch.ones(b, t + 1, n, n, dtype=torch.bool) if visible is None else visible
    return EpisodeBatch(
        obs=torch.randn(b, t + 1, n, inf.obs_dim, generator=g),
        state=torch.randn(b, t + 1, inf.state_dim, generator=g),
        visible=vis & ~torch.eye(n, dtype=torch.bool),
        relative=torch.randn(b, t + 1, n, n, inf.rel_dim, generator=g),
        actions=torch.randint(inf.n_actions, (b, t, n), generator=g),
        reward=torch.randn(b, t, generator=g),
        terminated=torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]),
        mask=torch.tensor([[1.0, 1.0, 1.0], [1.0, 1.0, 0.0]]),
    )


def masked(err, mask):
    """Mean of err (B, T[, N]) over the real steps, written as a loop."""
    total, count = 0.0, 0
    for bi in range(err.shape[0]):
        for ti in range(err.shape[1]):
            if mask[bi, ti]:
                vals = err[bi, ti].flatten()
                total += float(vals.sum())
                count += vals.numel()
    return total / count


def test_td_target_at_a_terminal_step():
    """y = r + gamma (1 - terminated) V': no bootstrap after a terminal step, truncation bootstraps."""
    lrn = learner("vdn", info())
    b = batch(info())
    y = lrn.td_target(b, torch.full((2, 3), 10.0))
    expected = b.reward + GAMMA * 10.0 * torch.tensor([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    torch.testing.assert_close(y, expected)
    torch.testing.assert_close(y[0, 2], b.reward[0, 2])  # the terminal step: r alone


def test_vdn_loss_with_double_q_by_hand():
    """VDN with double Q: the online net picks a', the target net values it; Q_tot is the sum."""
    inf = info()
    lrn = learner("vdn", inf)
    lrn.update(batch(inf, seed=1))  # online and target nets now differ (no sync for 1000 updates)
    b = batch(inf, seed=2)
    with torch.no_grad():
        q, _ = lrn.nets["agent"](b.obs)
        tq, _ = lrn.nets["target_agent"](b.obs)
    y = torch.zeros(2, 3)
    q_tot = torch.zeros(2, 3)
    for bi in range(2):
        for ti in range(3):
            nxt = sum(float(tq[bi, ti + 1, i, int(q[bi, ti + 1, i].argmax())]) for i in range(inf.n_agents))
            y[bi, ti] = b.reward[bi, ti] + GAMMA * (1 - b.terminated[bi, ti]) * nxt
            q_tot[bi, ti] = sum(float(q[bi, ti, i, int(b.actions[bi, ti, i])]) for i in range(inf.n_agents))
    expected = masked((q_tot - y) ** 2, b.mask)
    # the test means something only if selecting a' with the target net would give another loss
    assert not q[:, 1:].argmax(-1).equal(tq[:, 1:].argmax(-1))
    assert lrn.update(b)["td_loss"] == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("algo", ["ow_qmix", "cw_qmix"])
def test_weighted_qmix_weights_by_hand(algo):
    """OW: w = 1 where Q_tot < y (underestimates), alpha elsewhere. CW: w = 1 where u is the
    greedy joint action or y > Q*(s, u*), alpha elsewhere. y = r + gamma Q*^-(s', u'*)."""
    inf = info(n=2)
    alpha = 0.25
    lrn = learner(algo, inf, wqmix={"alpha": alpha})
    lrn.update(batch(inf, seed=1))
    b = batch(inf, seed=3)
    nets = lrn.nets
    with torch.no_grad():
        q, _ = nets["agent"](b.obs)
        cq, _ = nets["central_agent"](b.obs)
        tcq, _ = nets["target_central_agent"](b.obs)
    w = torch.zeros(2, 3)
    td = torch.zeros(2, 3)
    torch.set_grad_enabled(False)
    for bi in range(2):
        for ti in range(3):
            greedy_next = q[bi, ti + 1].argmax(-1)
            star_next = nets["target_central_mixer"](tcq[bi, ti + 1].gather(-1, greedy_next[:, None]).T,
                                                     b.state[bi, ti + 1][None])
            y = float(b.reward[bi, ti] + GAMMA * (1 - b.terminated[bi, ti]) * star_next)
            a = b.actions[bi, ti]
            q_tot = float(nets["mixer"](q[bi, ti].gather(-1, a[:, None]).T, b.state[bi, ti][None]))
            if algo == "ow_qmix":
                full = q_tot < y
            else:
                greedy = q[bi, ti].argmax(-1)
                star_greedy = float(nets["central_mixer"](cq[bi, ti].gather(-1, greedy[:, None]).T,
                                                          b.state[bi, ti][None]))
                full = bool((a == greedy).all()) or y > star_greedy
            w[bi, ti] = 1.0 if full else alpha
            td[bi, ti] = w[bi, ti] * (q_tot - y) ** 2
    torch.set_grad_enabled(True)
    stats = lrn.update(b)
    assert 0 < (w == 1).sum() < b.mask.sum()  # both weights occur: the test can tell them apart
    assert stats["weight"] == pytest.approx(masked(w, b.mask), rel=1e-5)
    assert stats["td_loss"] == pytest.approx(masked(td, b.mask), rel=1e-4)


def test_qplex_lambda_weights_the_advantages():
    """QPLEX: Q_tot = sum_i V_i + sum_i lambda_i(s, u) A_i with V_i = w_i max Q_i + b_i,
    A_i = w_i (Q_i - max Q_i) and lambda_i = sum over heads of |key| sigmoid(agents) sigmoid(action)."""
    inf = info(n=3, a=4)
    lrn = learner("qplex", inf)
    mixer = lrn.nets["mixer"]
    g = torch.Generator().manual_seed(0)
    states = torch.randn(5, inf.state_dim, generator=g)
    q = torch.randn(5, 3, 4, generator=g)
    acts = torch.randint(4, (5, 3), generator=g)
    chosen, max_q = q.gather(-1, acts[..., None]).squeeze(-1), q.amax(-1)
    with torch.no_grad():
        out = lrn.mix(mixer, chosen, max_q, acts, states)
        for row in range(5):
            s = states[row]
            w = mixer.hyper_w(s).abs() + 1e-10
            v = (w * max_q[row] + mixer.hyper_b(s)).sum()
            sa = torch.cat([s, torch.nn.functional.one_hot(acts[row], 4).float().flatten()])
            key = mixer.key(s).abs() + 1e-10  # (heads,)
            agents = torch.sigmoid(mixer.agents(s)).view(mixer.heads, 3)
            action = torch.sigmoid(mixer.action(sa)).view(mixer.heads, 3)
            lam = (key[:, None] * agents * action).sum(0)
            adv = w * (chosen[row] - max_q[row])
            assert (lam - 1).abs().max() > 0.05  # lambda is not the identity here
            assert float(out[row]) == pytest.approx(float(v + (lam * adv).sum()), rel=1e-5, abs=1e-6)
            assert float(out[row]) != pytest.approx(float(v + adv.sum()), rel=1e-3)


# -- AVGM -------------------------------------------------------------------------------------------
def test_candidate_actions_hand_built():
    """All lazy, then for each action b and m = 1..K: the m nearest take b, the rest stay lazy."""
    lazy = torch.tensor([[2, 1]])  # one agent, K = 2 neighbours: lazy actions 2 and 1
    cand = candidate_actions(lazy, 3)[0].tolist()
    assert cand == [[2, 1],
                    [0, 1], [0, 0],  # b = 0: the nearest cooperates; both do
                    [1, 1], [1, 1],
                    [2, 1], [2, 2]]
    # every count m of cooperators (b = 0) with the others lazy is offered: the pivotal m = k - 1 too
    many = candidate_actions(torch.full((1, 4), 2), 3)[0]
    counts = {int((row == 0).sum()) for row in many}
    assert counts == {0, 1, 2, 3, 4}


def test_encoder_binds_actions_to_neighbours():
    """The attention weights and values depend on which neighbour takes which action: swapping
    two neighbours' actions changes the logits, and the encoder is the attention written out."""
    torch.manual_seed(0)
    enc = ActionEncoder(5, 2, 3, z_dim=8, embed=6, hidden=10)
    obs = torch.randn(1, 5)
    rel = torch.tensor([[[1.0, 0.0], [0.0, -2.0]]])  # two neighbours at different places
    valid = torch.ones(1, 2, dtype=torch.bool)
    swapped = 0
    for b1 in range(3):
        for b2 in range(3):
            act = torch.tensor([[b1, b2]])
            # written out: e_j = W_r [rel, |rel|] + b + E onehot(a_j); w = softmax(q . W_k e_j / sqrt(d))
            feats = torch.cat([rel, rel.norm(dim=-1, keepdim=True)], -1)
            e = enc.embed_rel(feats) + torch.nn.functional.one_hot(act, 3).float() @ enc.embed_act.weight
            score = (enc.query(obs).unsqueeze(-2) * enc.key(e)).sum(-1) * enc.scale
            w = torch.softmax(score, -1)
            expected = enc.out((w.unsqueeze(-1) * e).sum(-2))
            got = enc(obs, rel, act, valid)
            torch.testing.assert_close(got, expected)
            other = enc(obs, rel, act.flip(-1), valid)
            swapped += int(b1 != b2 and not torch.allclose(got, other))
    assert swapped == 6  # every pair of different actions: (b1, b2) and (b2, b1) are told apart
    # candidate sets (..., C, K) give the same logits as one set at a time
    acts = torch.tensor([[[0, 1], [2, 2], [1, 0]]])
    att = enc.attend(obs, rel, valid)
    many = enc.logits(att, acts)
    for c in range(3):
        torch.testing.assert_close(many[:, c], enc.logits(att, acts[:, c]))
    # nobody visible: one all-zero neighbour, whatever the actions
    none = torch.zeros(1, 2, dtype=torch.bool)
    torch.testing.assert_close(enc(obs, rel, torch.tensor([[0, 0]]), none), enc(obs, rel, torch.tensor([[2, 1]]), none))


def test_sigmoid_pool_counts_where_softmax_attention_cannot():
    """Three neighbours, one action (0, 'cooperate') scored far above the rest. Softmax attention puts
    all the weight on the cooperators, so one, two or three of them pool to the same vector (the
    same logits); sigmoid gates sum them, so the count survives. The gated sum written out too."""
    torch.manual_seed(0)
    obs, rel = torch.randn(1, 5), torch.zeros(1, 3, 2)
    valid = torch.ones(1, 3, dtype=torch.bool)
    acts = torch.tensor([[[0, 1, 1], [0, 0, 1], [0, 0, 0]]])  # 1, 2, 3 cooperators
    for pool in ("softmax", "sigmoid"):
        enc = ActionEncoder(5, 2, 3, z_dim=8, embed=6, hidden=10, pool=pool)
        att = enc.attend(obs, rel, valid)
        att = Attended(att.s_rel, att.s_act + torch.tensor([60.0, 0.0, 0.0]), att.rel_h, att.valid)
        lg = enc.logits(att, acts)[0]  # (3 counts, Z)
        if pool == "softmax":
            torch.testing.assert_close(lg[0], lg[1]), torch.testing.assert_close(lg[1], lg[2])
        else:
            assert not torch.allclose(lg[0], lg[1], atol=1e-3) and not torch.allclose(lg[1], lg[2], atol=1e-3)
            e = enc.embed_rel(torch.zeros(1, 3, 3)) + enc.embed_act(acts[0, 1])  # two cooperators
            w = torch.sigmoid(att.s_rel[0] + att.s_act[0, acts[0, 1]])
            torch.testing.assert_close(lg[1], enc.out((w.unsqueeze(-1) * e).sum(-2))[0])
    with pytest.raises(ValueError, match="softmax, sigmoid"):
        ActionEncoder(5, 2, 3, pool="max")


def test_greedy_marginal_pivotal_case():
    """k = 2 of N = 3: agent i's Q_coll per category 'how many of the two others cooperate'
    (0, 1, 2) as a VDN share of the team payoff would give it. Searching z* over the candidates
    finds the pivotal z = 1, where cooperating is worth R + P more than the lazy action."""
    r, p = 1.0, 2.0
    # actions: 0 cooperate, 1 lazy.
    q_coll = torch.tensor([[-p / 3, 0.0],          # nobody else cooperates: alone, -P
                           [2 * r / 5, -2 * p / 5],  # one other: i decides
                           [r / 3, r / 5]])        # both others: i free-rides if lazy
    lazy = torch.tensor(1)
    phi, z_star = greedy_marginal(q_coll, lazy, candidates=torch.tensor([0, 1, 2]))
    assert int(z_star) == 1
    torch.testing.assert_close(phi, torch.tensor([2 * r / 5 + 2 * p / 5, 0.0]))
    # searching only "every other does the same" (0 and 2) finds the free-riding row
    phi_h, z_h = greedy_marginal(q_coll, lazy, candidates=torch.tensor([0, 2]))
    assert int(z_h) == 2 and phi_h[0] < phi[0]


def test_replayed_category_wins_near_ties():
    """``avgm.replayed_tie``: grid lift's third agent. Candidate 0: a neighbour joins it on a second
    cargo (attack worth R, but the neighbour is busy); the replayed one (last): the pair lifts and
    joining it (action 0 here too: a third attacker is free) or staying is worth the same R less noise.
    The plain argmax (tie 0) takes candidate 0; within the tie the replayed category is z*, and there
    attacking the second cargo (action 1) is the lone attack, worth P less than staying (action 2)."""
    from avgm_arms.modules.avgm import greedy_over_candidates

    r, p = 1.0, 0.3
    q_cand = torch.tensor([[[r, r + 0.05, 0.0],          # optimistic: a neighbour attacks my second cargo
                            [r, r - p, r]]])             # replayed: the pair lifts the first cargo
    cand, lazy = torch.tensor([[3, 7]]), torch.tensor([2])
    phi, z = greedy_over_candidates(q_cand, cand, lazy)
    assert int(z) == 3
    torch.testing.assert_close(phi, torch.tensor([[r, r + 0.05, 0.0]]))
    phi, z = greedy_over_candidates(q_cand, cand, lazy, last_tie=0.1)
    assert int(z) == 7
    torch.testing.assert_close(phi, torch.tensor([[0.0, -p, 0.0]]))
    phi, z = greedy_over_candidates(q_cand, cand, lazy, last_tie=0.04)  # 0.05 apart: outside the tie
    assert int(z) == 3
    # codes (continuous encoder output): the same pick, z* the replayed code
    codes = torch.tensor([[[1.0, 0.0], [0.0, 1.0]]])
    phi, z = greedy_over_candidates(q_cand, codes, lazy, last_tie=0.1)
    torch.testing.assert_close(z, torch.tensor([[0.0, 1.0]]))


@pytest.mark.parametrize("visible_all,z_search,output,mixer", [
    (True, "usage", "categorical", "qmix"), (False, "usage", "categorical", "qmix"),
    (True, "candidates", "categorical", "qmix"), (False, "candidates", "categorical", "qmix"),
    (False, "candidates", "continuous", "qmix"), (False, "candidates", "categorical", "vdn"),
    (True, "candidates", "continuous", "vdn"), (False, "candidates", "continuous", "declared"),
    (False, "candidates", "continuous", "separate")])
def test_avgm_losses_by_hand(visible_all, z_search, output, mixer):
    """AVGM's TD (Eqs. 6-7), policy (Eqs. 9-11) and encoder (Eq. 12) losses, recomputed with loops:
    Q_c = Q_coll(z_i, a_i) if M_i > 0 else Q_alone(a_i); y = r + gamma Q_tot^-(max_a Q_c^-(z', a)),
    z' from the replayed next actions; a_l = argmax Q_alone; (z*, a*) = argmax Q_coll over every
    category (z_search=usage before any update allows all); phi* = Q_coll(z*, a) - Q_coll(z*, a_l).
    With a continuous encoder output z is the code tanh(logits) and z* the best candidate's code;
    with the VDN mixer Q_tot is the plain sum of the Q_c. ``mixer="declared"``: QMIX with
    ``lazy_action=declared``, a_l the task's lazy action (here 1) for every agent instead of argmax Q_alone;
    ``mixer="separate"``: QMIX with ``alone_net=separate``, Q_alone its own network."""
    declared, separate = mixer == "declared", mixer == "separate"
    mixer = "qmix" if declared or separate else mixer
    inf = EnvInfo(3, 3, 4, 5, 2, 3, ("a0", "a1", "a2"), 0, lazy_action=1)
    zd = 16
    lrn = learner("avgm", inf, avgm={"z_search": z_search, "policy_actions": "all", "z_dim": zd, "alone_td": "off",
                                     "encoder_output": output, "mixer": mixer,
                                     "lazy_action": "declared" if declared else "alone",
                                     "alone_net": "separate" if separate else "shared"})

    def lazy_of(alone_values):
        return 1 if declared else int(alone_values.argmax())
    continuous = output == "continuous"
    with torch.no_grad():  # targets unlike their networks, so that mixing the two up shows
        g = torch.Generator().manual_seed(1)
        for name, net in lrn.nets.items():
            if name.startswith("target_"):
                for p in net.parameters():
                    p.add_(0.1 * torch.randn(p.shape, generator=g))
    vis = torch.ones(2, 4, 3, 3, dtype=torch.bool)
    if not visible_all:
        vis[:, :, 0] = False  # agent 0 sees nobody: Q_alone for it (M_0 = 0)
        vis[1, 1] = False  # and nobody sees anyone at one step
    b = batch(inf, seed=5, visible=vis)  # a batch where the replayed category sometimes wins the search
    nets = lrn.nets
    with torch.no_grad():
        feat, _ = nets["critic"].features(b.obs)
        t_feat, _ = nets["target_critic"].features(b.obs)
        qp, _ = nets["policy"](b.obs)
        alone_all = nets["alone"](b.obs)[0] if separate else nets["critic"].out(feat)
        t_alone_all = nets["target_alone"](b.obs)[0] if separate else nets["target_critic"].out(t_feat)
    n, t_len = 3, 3
    visible = b.visible

    def neighbours(bi, ti, i):
        return [j for j in range(n) if visible[bi, ti, i, j]]

    def category(bi, ti, i, acts):
        """The encoder's argmax for agent i's neighbours (nearest first) taking acts[j]."""
        js = neighbours(bi, ti, i)
        js.sort(key=lambda j: float(b.relative[bi, ti, i, j].norm()))
        rel = torch.zeros(1, 2, 2)
        act = torch.zeros(1, 2, dtype=torch.long)
        valid = torch.zeros(1, 2, dtype=torch.bool)
        for slot, j in enumerate(js):
            rel[0, slot], act[0, slot], valid[0, slot] = b.relative[bi, ti, i, j], acts[j], True
        with torch.no_grad():
            logits = nets["encoder"](b.obs[bi, ti, i][None], rel, act, valid)[0]
        return torch.tanh(logits) if continuous else int(logits.argmax(-1))

    td = torch.zeros(2, 3)
    pol = torch.zeros(2, 3, n, inf.n_actions)
    for bi in range(2):
        for ti in range(t_len):
            a = b.actions[bi, ti]
            q_c, next_c = [], []
            nxt_acts = b.actions[bi, ti + 1] if ti + 1 < t_len else qp[bi, ti + 1].argmax(-1)
            for i in range(n):
                alone = alone_all[bi, ti, i]
                if neighbours(bi, ti, i):
                    z = category(bi, ti, i, a)
                    head = torch.no_grad()(lambda zz: nets["coll_head"](feat[bi, ti, i], torch.as_tensor(zz)))
                    q_c.append(head(z)[a[i]])
                    lazy = lazy_of(alone)
                    if z_search == "usage":  # every category (all allowed before the first update)
                        cands = range(zd)
                    else:  # the categories of: all neighbours lazy; the m nearest take b, the rest lazy; replayed
                        lazies = [lazy_of(alone_all[bi, ti, j]) for j in range(n)]
                        js = sorted(neighbours(bi, ti, i), key=lambda j: float(b.relative[bi, ti, i, j].norm()))
                        sets = [list(lazies)]
                        for act_b in range(inf.n_actions):
                            for m_near in range(1, 3):
                                acts = list(lazies)
                                for j in js[:m_near]:
                                    acts[j] = act_b
                                sets.append(acts)
                        cands = [category(bi, ti, i, torch.tensor(acts)) for acts in sets] + [z]
                    z_star = max(cands, key=lambda zz: float(head(zz).max()))
                    target = head(z_star) - head(z_star)[lazy]
                else:
                    q_c.append(alone[a[i]])
                    target = alone
                pol[bi, ti, i] = (qp[bi, ti, i] - target) ** 2
                if neighbours(bi, ti + 1, i):
                    z_next = category(bi, ti + 1, i, nxt_acts)
                    next_c.append(nets["target_coll_head"](t_feat[bi, ti + 1, i], torch.as_tensor(z_next)).max())
                else:
                    next_c.append(t_alone_all[bi, ti + 1, i].max())
            if mixer == "vdn":
                q_tot, nxt = torch.stack(q_c).sum(), torch.stack(next_c).sum()
            else:
                q_tot = nets["mixer"](torch.stack(q_c)[None], b.state[bi, ti][None])
                nxt = nets["target_mixer"](torch.stack(next_c)[None], b.state[bi, ti + 1][None])
            y = b.reward[bi, ti] + GAMMA * (1 - b.terminated[bi, ti]) * nxt
            td[bi, ti] = float((q_tot - y) ** 2)
    stats = lrn.update(b)
    assert stats["td_loss"] == pytest.approx(masked(td, b.mask), rel=1e-4)
    assert stats["policy_loss"] == pytest.approx(masked(pol.mean(-1), b.mask), rel=1e-4)


@pytest.mark.parametrize("output", ["categorical", "continuous"])
def test_avgm_encoder_loss_by_hand(output):
    """Eq. 12: (sum_i p_r(o_i, z_i, a_i) - r_t)^2 over the real steps; z_i the one-hot category or,
    with a continuous encoder output, the code tanh(logits)."""
    inf = info(n=2, a=3)
    lrn = learner("avgm", inf, avgm={"z_dim": 4, "encoder_output": output})
    b = batch(inf, seed=5)
    enc, rm = lrn.nets["encoder"], lrn.nets["reward_model"]
    err = torch.zeros(2, 3)
    with torch.no_grad():
        for bi in range(2):
            for ti in range(3):
                total = 0.0
                for i in range(2):
                    j = 1 - i
                    logits = enc(b.obs[bi, ti, i][None], b.relative[bi, ti, i, j].view(1, 1, 2),
                                 b.actions[bi, ti, j].view(1, 1), torch.ones(1, 1, dtype=torch.bool))
                    z = torch.nn.functional.one_hot(logits.argmax(-1), 4).float()
                    if output == "continuous":
                        z = torch.tanh(logits)
                    total += float(rm(b.obs[bi, ti, i][None], z, b.actions[bi, ti, i].view(1)))
                err[bi, ti] = (total - b.reward[bi, ti]) ** 2
    assert lrn.update(b)["encoder_loss"] == pytest.approx(masked(err, b.mask), rel=1e-4)


def test_avgm_lazy_action_is_the_argmax_of_q_alone():
    """Eq. 9 in the recording path as in training: phi*(a_l) = 0 where a_l = argmax Q_alone."""
    inf = info(n=2, a=4)
    lrn = learner("avgm", inf, avgm={"z_dim": 6})
    obs = torch.randn(7, 2, inf.obs_dim, generator=torch.Generator().manual_seed(0))
    out = lrn.explain(obs, None)
    _, alone = lrn.critic_values("", obs.unsqueeze(1))
    lazy = alone[:, 0].argmax(-1)
    assert (out["phi"].gather(-1, lazy[..., None]) == 0).all()
    assert not (alone[:, 0].argmin(-1) == lazy).all()


@pytest.mark.parametrize("neighbours", ["all", "visible", "half_visible"])
def test_explanations_pick_neighbours_without_a_draw(neighbours):
    """explain and the diagnostics see every other agent with neighbours=all, only the visible ones
    otherwise, and half_visible as visible (no random half outside training)."""
    inf = info(n=8)
    lrn = learner("avgm", inf, avgm={"neighbours": neighbours})
    pos = torch.arange(8.0).view(8, 1) * torch.tensor([1.0, 0.0])  # on a line, one apart
    relative = (pos.view(1, 8, 2) - pos.view(8, 1, 2)).unsqueeze(0)  # (1, N, N, 2): j relative to i
    nobody = torch.zeros(1, 8, 8, dtype=torch.bool)
    idx, valid = lrn.neighbours_without_draw(nobody, relative)
    assert valid.shape == (1, 8, 4) and (valid == (neighbours == "all")).all()
    if neighbours == "all":
        assert idx[0, 0].tolist() == [1, 2, 3, 4]  # nearest first
    everybody = ~torch.eye(8, dtype=torch.bool).unsqueeze(0)
    idx, valid = lrn.neighbours_without_draw(everybody, relative)
    assert valid.all() and idx[0, 0].tolist() == [1, 2, 3, 4]  # a random half would drop about 16 of 32


def test_avgm_declared_lazy_action_replaces_the_argmax_of_q_alone():
    """lazy_action=declared: phi*(a_l) = 0 at the task's lazy action, not at argmax Q_alone; a task that
    declares none is refused naming the field and the valid choice."""
    inf = EnvInfo(2, 4, 4, 5, 2, 3, tuple(f"a{i}" for i in range(4)), 0, lazy_action=3)
    lrn = learner("avgm", inf, avgm={"z_dim": 6, "lazy_action": "declared"})
    obs = torch.randn(7, 2, inf.obs_dim, generator=torch.Generator().manual_seed(0))
    out = lrn.explain(obs, None)
    _, alone = lrn.critic_values("", obs.unsqueeze(1))
    assert (out["phi"][..., 3] == 0).all()
    assert (alone[:, 0].argmax(-1) != 3).any()  # the declared action is not Q_alone's choice here
    with pytest.raises(ConfigError, match="avgm.lazy_action.*'alone'"):
        learner("avgm", info(n=2, a=4), avgm={"lazy_action": "declared"})


def test_the_tasks_declare_a_lazy_action_that_cannot_cooperate():
    from avgm_arms import make_env

    for task, name in [("matrix", "lazy_1"), ("grid_lift", "stay"), ("colift", "idle")]:
        inf = make_env(task).info
        assert inf.action_names[inf.lazy_action] == name
        assert inf.lazy_action not in inf.cooperative_actions


def test_buffer_counts_successful_steps():
    """buffer_success_steps: the steps stored with the env's success flag (matrix game: reward R)."""
    import numpy as np

    from avgm_arms import make_env
    from avgm_arms.buffer import ReplayBuffer
    from avgm_arms.runner import Runner

    runner = Runner(lambda: make_env("matrix", n_agents=2, n_actions=2, penalty=0.5), 32)
    lrn = learner("avgm", runner.info)
    buf = ReplayBuffer(runner.info, 64)
    data, _ = runner.run(lrn, 1.0, list(range(32)), torch.Generator().manual_seed(0))
    buf.add(data)
    wins = int((data["reward"][:, 0] == 1.0).sum())
    assert 0 < wins < 32 and buf.success_steps() == wins
    assert np.array_equal(data["success"][:, 0] == 1.0, data["reward"][:, 0] == 1.0)
