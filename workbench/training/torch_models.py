"""The torch twins of the models' numpy/numba runtimes: what training differentiates.

Inference never needs them (`workbench.models` is torch-free); training builds them from a
model's parameters, optimises, and writes the parameters back.
"""

from __future__ import annotations

import numpy as np
import torch

from workbench.models.gru import GruConfig, GruModel, GruScales
from workbench.models.narmax import NarmaxModel


class TorchNarmax(torch.nn.Module):
    """The same model in torch (float64), for Adam/BPTT training and as the reference."""

    def __init__(self, model: NarmaxModel):
        super().__init__()
        c, d = model.config, model.lags.width
        h = c.hidden
        t = torch.as_tensor(model.theta, dtype=torch.float64)
        self.W1 = torch.nn.Parameter(t[:h * d].reshape(h, d).clone())
        self.b1 = torch.nn.Parameter(t[h * d:h * d + h].clone())
        self.W2 = torch.nn.Parameter(t[h * d + h:h * d + 2 * h].clone())
        self.b2 = torch.nn.Parameter(t[h * d + 2 * h:h * d + 2 * h + 1].clone())
        self.c = torch.nn.Parameter(t[h * d + 2 * h + 1:].clone())
        args = model.kernel_args()
        self.na = c.na
        self.register_buffer("A", torch.as_tensor(args[3]))
        self.skip, self.eq, self.oscale = args[4], bool(args[5]), args[7]
        self.static = [int(i) for i in args[6]]
        self.register_buffer("ca", torch.as_tensor(args[8]))

    def theta(self) -> np.ndarray:
        return torch.cat([self.W1.reshape(-1), self.b1, self.W2, self.b2, self.c]).detach().numpy()

    def net(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(x @ self.W1.T + self.b1) @ self.W2 + self.b2

    def forward(self, X: torch.Tensor, hist: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Free run. Shapes: X (B, T, D − na) exogenous; hist (B, na) creep-free outputs,
        newest first; z (B, nc) creep states -> (B, T) normalised outputs."""
        outs = []
        for k in range(X.shape[1]):
            x = torch.cat([hist @ self.A.T, X[:, k]], dim=1)
            out = self.net(x)
            if self.eq:
                rest = torch.zeros_like(x)
                rest[:, self.static] = x[:, self.static]
                out = out - self.net(rest)
            ync = self.skip * hist[:, 0] + self.oscale * out
            z = self.ca * z + (1 - self.ca) * ync[:, None]
            outs.append(ync + z @ self.c)
            hist = torch.cat([ync[:, None], hist[:, :-1]], dim=1)
        return torch.stack(outs, dim=1)


class TorchGru(torch.nn.Module):
    def __init__(self, hidden: int, n_in: int = 3):
        super().__init__()
        self.gru = torch.nn.GRU(n_in, hidden, batch_first=True)
        self.fc = torch.nn.Linear(hidden, 1)

    def forward(self, x: torch.Tensor, h0: torch.Tensor | None = None) -> torch.Tensor:
        """Shape: x (B, T, 3) -> (B, T) normalised outputs."""
        z, _ = self.gru(x, h0)
        return self.fc(z).squeeze(-1)


def gru_from_torch(config: GruConfig, scales: GruScales, rate_hz: float,
                   net: TorchGru) -> GruModel:
    """A `GruModel` holding ``net``'s weights as float64 arrays."""
    sd = {k: v.detach().to(torch.float64).cpu().numpy() for k, v in net.state_dict().items()}
    return GruModel(config, scales, rate_hz, sd)


def gru_to_torch(model: GruModel) -> TorchGru:
    """The torch twin of ``model`` (float64)."""
    net = TorchGru(model.config.hidden).double()
    net.load_state_dict({k: torch.as_tensor(v) for k, v in model.weights.items()})
    return net


class TorchMLP(torch.nn.Module):
    def __init__(self, n_in: int, hidden: int, n_out: int):
        super().__init__()
        self.hidden = torch.nn.Linear(n_in, hidden)
        self.out = torch.nn.Linear(hidden, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(torch.tanh(self.hidden(x)))
