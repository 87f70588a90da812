"""The torch side of predictor ``nn``: the network and its trainer. Imported only when a
predictor is built (``modlearn plugins`` must not import torch)."""

from __future__ import annotations

import io

import numpy as np
import torch
from torch import nn


class FactoredNet(nn.Module):
    """Embeddings of the state components and the action -> MLP -> one categorical head per
    successor factor group, a terminal logit and two expected rewards (continue, terminal)."""

    def __init__(self, state_shape, n_actions, group_sizes, embed_dim, hidden, layers) -> None:
        super().__init__()
        self.embeds = nn.ModuleList(nn.Embedding(int(n), embed_dim) for n in state_shape)
        self.action = nn.Embedding(int(n_actions), embed_dim)
        dims = [embed_dim * (len(state_shape) + 1)] + [hidden] * layers
        self.body = nn.ModuleList(nn.Linear(i, o) for i, o in zip(dims[:-1], dims[1:], strict=True))
        self.group_sizes = [int(g) for g in group_sizes]
        self.head = nn.Linear(dims[-1], sum(self.group_sizes) + 3)

    def forward(self, comps: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = torch.cat([e(comps[:, i]) for i, e in enumerate(self.embeds)] + [self.action(action)], dim=1)
        for layer in self.body:
            h = torch.relu(layer(h))
        return self.head(h)


class Trainer:
    """The network, its Adam optimiser and the mini-batch step, on one device."""

    def __init__(self, cfg, state_shape, n_actions, group_sizes, seed: int) -> None:
        self.device = torch.device(cfg.device)
        self.group_sizes = [int(g) for g in group_sizes]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed) % (2**63))
            self.net = FactoredNet(state_shape, n_actions, group_sizes, cfg.embed_dim, cfg.hidden, cfg.layers)
        self.net.to(self.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
        self.reward_weight = float(cfg.reward_weight)

    def step(self, comps, action, targets, term, reward) -> float:
        """One gradient step on a mini-batch (numpy arrays); returns the loss."""
        dev = self.device
        c = torch.as_tensor(comps, dtype=torch.long, device=dev)
        a = torch.as_tensor(action, dtype=torch.long, device=dev)
        y = torch.as_tensor(targets, dtype=torch.long, device=dev)
        t = torch.as_tensor(term, dtype=torch.float32, device=dev)
        r = torch.as_tensor(reward, dtype=torch.float32, device=dev)
        out = self.net(c, a)
        loss = torch.zeros((), device=dev)
        start = 0
        for g, size in enumerate(self.group_sizes):
            loss = loss + nn.functional.cross_entropy(out[:, start : start + size], y[:, g])
            start += size
        loss = loss + nn.functional.binary_cross_entropy_with_logits(out[:, start], t)
        r_pred = torch.where(t > 0.5, out[:, start + 2], out[:, start + 1])
        loss = loss + self.reward_weight * nn.functional.mse_loss(r_pred, r)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return float(loss.detach())

    def numpy_weights(self) -> dict[str, np.ndarray]:
        """The parameters as float64 numpy arrays, for the numpy inference path."""
        return {k: v.detach().to("cpu", torch.float64).numpy().copy() for k, v in self.net.state_dict().items()}

    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        torch.save({"model": self.net.state_dict(), "optim": self.opt.state_dict()}, buf)
        return buf.getvalue()

    def from_bytes(self, data: bytes) -> None:
        blob = torch.load(io.BytesIO(data), map_location=self.device, weights_only=True)
        self.net.load_state_dict(blob["model"])
        self.opt.load_state_dict(blob["optim"])
