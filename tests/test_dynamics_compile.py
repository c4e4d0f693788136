"""The torch.compile path of the rigid articulated-body dynamics gives the reference answer."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from dynamics_refs import PinRef

from snake_rl.dynamics import SnakeDynamics, SnakeParams

pytest.importorskip("pinocchio")


@pytest.mark.slow  # a cold inductor compile takes ~20-40 s of CPU; warm (cached on disk) a few seconds
def test_compiled_forward_dynamics_and_step_match_pinocchio_and_eager():
    params = SnakeParams(n_links=2, link_length=[0.3, 0.2], link_mass=[0.5, 0.3], armature=2e-3, damping=0.01)
    rng = np.random.default_rng(0)
    q, qd, tau = (rng.uniform(-2, 2, (3, 4)) for _ in range(3))
    # forward_dynamics and both integrators share one compiled graph (stage coefficients are tensors)
    fast = SnakeDynamics(params, compile=True)
    eager = SnakeDynamics(params)
    t = [torch.as_tensor(x) for x in (q, qd, tau)]
    qdd = fast.forward_dynamics(*t).numpy()
    assert fast._fast._stage not in (None, False)  # it really compiled (a failure would fall back with a warning)
    ref = PinRef(params)
    for k in range(3):
        expected = ref.forward_dynamics(q[k], qd[k], tau[k])
        np.testing.assert_allclose(qdd[k], expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    for a, b in zip(fast.step(*t, 0.01), eager.step(*t, 0.01)):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    euler = dict(integrator="semi_implicit_euler", substeps=2)
    fast_e, eager_e = SnakeDynamics(params, compile=True, **euler), SnakeDynamics(params, **euler)
    fast_e._fast = fast._fast  # reuse the compiled graph
    for a, b in zip(fast_e.step(*t, 0.02), eager_e.step(*t, 0.02)):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    assert fast._fast._stage is not False  # no fallback happened


def test_bad_compile_flag():
    with pytest.raises(ValueError, match="compile"):
        SnakeDynamics(SnakeParams(), compile="yes")
