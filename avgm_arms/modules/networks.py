"""Per-agent networks (parameters shared across agents) and a small MLP helper."""

from __future__ import annotations

import torch
from torch import nn


class MLP(nn.Sequential):
    """Linear layers with ReLU between them: ``MLP([in, h1, ..., out])``; no activation at the end."""

    def __init__(self, sizes: list[int]):
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(nn.Linear(a, b))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        super().__init__(*layers)


class AgentNet(nn.Module):
    """One agent's network, shared by all agents: ``fc -> (GRU | fc) -> fc -> out``.

    The paper's appendix: two 64-unit layers (the second a GRU over the history when ``rnn``, giving
    tau_i), one 32-unit layer after, then the output layer of ``out_dim`` values.
    """

    def __init__(self, in_dim: int, out_dim: int, hidden: int = 64, rnn: bool = False):
        super().__init__()
        self.hidden, self.rnn = hidden, rnn
        self.fc_in = nn.Linear(in_dim, hidden)
        self.core = nn.GRU(hidden, hidden, batch_first=True) if rnn else nn.Linear(hidden, hidden)
        self.fc_mid = nn.Linear(hidden, hidden // 2)
        self.out = nn.Linear(hidden // 2, out_dim)
        self.feature_dim = hidden // 2

    def forward(self, x: torch.Tensor, h0: torch.Tensor | None = None):
        """x: (B, T, N, I) inputs; h0: (B, N, H) GRU state or None (zeros).

        Returns ``(out (B, T, N, out_dim), h_T (B, N, H) or None)``.
        """
        feat, h_t = self.features(x, h0)
        return self.out(feat), h_t

    def features(self, x: torch.Tensor, h0: torch.Tensor | None = None):
        """The last hidden layer (B, T, N, H/2) and h_T; the GRU runs over the whole sequence in one
        call (no Python loop over time)."""
        b, t, n, _ = x.shape
        y = torch.relu(self.fc_in(x))
        h_t = None
        if self.rnn:
            seq = y.transpose(1, 2).reshape(b * n, t, self.hidden)  # (B*N, T, H)
            h = None if h0 is None else h0.reshape(1, b * n, self.hidden)
            seq, h_last = self.core(seq, h)
            y = seq.reshape(b, n, t, self.hidden).transpose(1, 2)
            h_t = h_last.reshape(b, n, self.hidden)
        else:
            y = torch.relu(self.core(y))
        return torch.relu(self.fc_mid(y)), h_t
