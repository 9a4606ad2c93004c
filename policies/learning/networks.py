"""The Q-network shared by all robots, and the target-network update.

One small MLP maps the observation of a (robot, task) pair to the two action values of Eq. 5:
output 0 is ``Q(s, refuse)`` and output 1 is ``Q(s, accept)``. All robots share the network (the
paper's shared decision-making strategy); the target network of DQN is a second copy refreshed by
:func:`hard_update`.

For acting, :meth:`QNetwork.numpy_q_values` evaluates the same MLP in numpy: the batches of one decision
epoch are small (a few hundred pairs), where torch's per-call overhead dominates. On the CPU the numpy
weights are views of the parameters (no copy: an optimizer step or a ``load_state_dict`` is seen at once);
on a GPU they are copied back when :meth:`QNetwork.mark_stale` says the weights changed.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch import nn

__all__ = ["ACCEPT", "REFUSE", "QNetwork", "hard_update", "limit_blas_threads"]

#: Action indices (Eq. 5): a = 0 refuses the task, a = 1 accepts it.
REFUSE = 0
ACCEPT = 1


class QNetwork(nn.Module):
    """MLP with ReLU activations giving ``[Q(refuse), Q(accept)]`` for each observation.

    Args:
        obs_dim: Length of one (robot, task) observation.
        hidden: Widths of the hidden layers.
    """

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        if obs_dim < 1:
            raise ValueError(f"QNetwork: obs_dim must be >= 1, got {obs_dim}")
        self.obs_dim = int(obs_dim)
        self.hidden = tuple(int(h) for h in hidden)
        layers: list[nn.Module] = []
        width = self.obs_dim
        for h in self.hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, 2))
        self.net = nn.Sequential(*layers)
        self._np: list[tuple[np.ndarray, np.ndarray]] | None = None
        self._np_key: tuple[int, ...] = ()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Return Q-values of shape ``[..., 2]`` for observations of shape ``[..., obs_dim]``."""
        return self.net(obs)

    @torch.no_grad()
    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Numpy convenience for acting: float32 Q-values ``[..., 2]`` computed without gradients.

        Args:
            obs: Observations of shape ``[..., obs_dim]`` (a single observation is fine).
        """
        param = next(self.parameters())
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=param.device)
        return self.forward(x).cpu().numpy().astype(np.float32, copy=False)

    def mark_stale(self) -> None:
        """Say that the weights changed (needed only for a network off the CPU; cheap otherwise)."""
        if next(self.parameters()).device.type != "cpu":
            self._np = None

    def _numpy_layers(self) -> list[tuple[np.ndarray, np.ndarray]]:
        linears = [m for m in self.net if isinstance(m, nn.Linear)]
        key = tuple(p.data_ptr() for m in linears for p in (m.weight, m.bias))
        if self._np is None or key != self._np_key:  # views on the CPU; copies from a GPU
            self._np = [(m.weight.detach().cpu().numpy().T, m.bias.detach().cpu().numpy()) for m in linears]
            self._np_key = key
        return self._np

    def numpy_q_values(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`q_values` computed in numpy (float32; equal to it up to float rounding).

        Args:
            obs: Observations of shape ``[..., obs_dim]``.
        """
        layers = self._numpy_layers()
        x = np.asarray(obs, dtype=np.float32)
        shape = x.shape[:-1]
        h = x.reshape(-1, self.obs_dim)
        for w, b in layers[:-1]:
            h = h @ w
            h += b
            np.maximum(h, 0.0, out=h)
        w, b = layers[-1]
        out = h @ w
        out += b
        return out.reshape(*shape, 2)


def hard_update(target: nn.Module, online: nn.Module) -> None:
    """Copy the weights of ``online`` into ``target`` (DQN's periodic target-network refresh)."""
    target.load_state_dict(online.state_dict())


def limit_blas_threads(n: int) -> bool:
    """Best effort: let the OpenBLAS that numpy loaded use ``n`` threads (Linux; True if one was set).

    This is for numpy what ``torch.set_num_threads`` is for torch; training sets it to
    ``training.torch_threads``. The acting matmuls are small, and on a busy 2-core machine a threaded
    OpenBLAS made them six times slower than with one thread (``benchmarks/bench_training.py inference``).
    """
    maps = Path("/proc/self/maps")
    if not maps.is_file():
        return False
    paths = {line.split()[-1] for line in maps.read_text().splitlines() if "openblas" in line.lower()}
    done = False
    for path in sorted(p for p in paths if ".so" in p):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in (
            "scipy_openblas_set_num_threads64_",
            "scipy_openblas_set_num_threads",
            "openblas_set_num_threads64_",
            "openblas_set_num_threads",
        ):
            fn = getattr(lib, name, None)
            if fn is not None:
                fn(ctypes.c_int(int(n)))
                done = True
                break
    return done
