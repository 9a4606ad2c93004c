"""Tests for the shared Q-network and the target-network update."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from policies.learning.networks import ACCEPT, REFUSE, QNetwork, hard_update


def test_shapes_and_dtypes():
    torch.manual_seed(0)
    net = QNetwork(5, hidden=(16, 8))
    assert net(torch.zeros(7, 5)).shape == (7, 2)
    assert net(torch.zeros(3, 4, 5)).shape == (3, 4, 2)
    q = net.q_values(np.random.default_rng(0).normal(size=(6, 5)))  # float64 input is fine
    assert q.shape == (6, 2) and q.dtype == np.float32
    assert net.q_values(np.zeros(5)).shape == (2,)
    assert (REFUSE, ACCEPT) == (0, 1)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(5, 16), (16, 8), (8, 2)]


def test_q_values_matches_forward_without_grad():
    torch.manual_seed(1)
    net = QNetwork(4)
    obs = np.random.default_rng(1).normal(size=(10, 4)).astype(np.float32)
    q = net.q_values(obs)
    np.testing.assert_array_equal(q, net(torch.from_numpy(obs)).detach().numpy())
    assert all(p.grad is None for p in net.parameters())


def test_deterministic_under_manual_seed():
    obs = np.random.default_rng(2).normal(size=(8, 6))
    torch.manual_seed(42)
    a = QNetwork(6)
    torch.manual_seed(42)
    b = QNetwork(6)
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))
    torch.manual_seed(43)
    c = QNetwork(6)
    assert not np.array_equal(a.q_values(obs), c.q_values(obs))


def test_hard_update_copies_weights():
    torch.manual_seed(3)
    online, target = QNetwork(4), QNetwork(4)
    obs = np.random.default_rng(3).normal(size=(5, 4))
    assert not np.array_equal(online.q_values(obs), target.q_values(obs))
    hard_update(target, online)
    np.testing.assert_array_equal(online.q_values(obs), target.q_values(obs))
    with torch.no_grad():  # a copy, not shared storage
        next(online.parameters()).add_(1.0)
    assert not np.array_equal(online.q_values(obs), target.q_values(obs))


def test_rejects_bad_obs_dim():
    with pytest.raises(ValueError):
        QNetwork(0)


def test_numpy_q_values_match_torch_and_follow_weight_changes():
    torch.manual_seed(4)
    net, other = QNetwork(6, hidden=(32, 16)), QNetwork(6, hidden=(32, 16))
    obs = np.random.default_rng(4).normal(size=(3, 7, 6))
    q = net.numpy_q_values(obs)
    assert q.shape == (3, 7, 2) and q.dtype == np.float32
    np.testing.assert_allclose(q, net.q_values(obs), rtol=1e-5, atol=1e-5)
    opt = torch.optim.Adam(net.parameters(), lr=0.1)  # an in-place optimizer step is seen at once
    net(torch.as_tensor(obs, dtype=torch.float32)).sum().backward()
    opt.step()
    np.testing.assert_allclose(net.numpy_q_values(obs), net.q_values(obs), rtol=1e-5, atol=1e-5)
    assert not np.allclose(net.numpy_q_values(obs), q)
    hard_update(net, other)  # and so is a load_state_dict
    np.testing.assert_allclose(net.numpy_q_values(obs), other.q_values(obs), rtol=1e-5, atol=1e-5)


def test_limit_blas_threads_sets_numpys_openblas():  # Linux (CI): it reads /proc/self/maps
    import ctypes

    from policies.learning.networks import limit_blas_threads

    assert limit_blas_threads(1)
    maps = Path("/proc/self/maps").read_text().splitlines()
    paths = {line.split()[-1] for line in maps if "openblas" in line.lower()}
    lib = ctypes.CDLL(sorted(p for p in paths if ".so" in p)[0])
    getter = getattr(lib, "scipy_openblas_get_num_threads64_", None) or lib.openblas_get_num_threads
    assert getter() == 1


def test_an_acting_policy_limits_numpys_openblas_to_its_torch_threads():
    """Two acting processes on two cores were 3-20x slower with a threaded OpenBLAS: a QPolicy limits it."""
    import subprocess
    import sys

    code = (
        "import ctypes, pathlib\n"
        "def threads():\n"
        "    import numpy\n"
        "    maps = pathlib.Path('/proc/self/maps').read_text().splitlines()\n"
        "    p = sorted({l.split()[-1] for l in maps if 'openblas' in l.lower() and '.so' in l})[0]\n"
        "    lib = ctypes.CDLL(p)\n"
        "    g = getattr(lib, 'scipy_openblas_get_num_threads64_', None) or lib.openblas_get_num_threads\n"
        "    return g()\n"
        "from policies.learning.networks import limit_blas_threads\n"
        "limit_blas_threads(2)\n"
        "before = threads()\n"
        "from policies.learning.dqn import ImprovedDQNPolicy\n"
        "ImprovedDQNPolicy()\n"
        "print(before, threads())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["2", "1"]
