"""The point-to-point term of ICP's normal equations in closed form equals the explicit Jacobian's."""

from __future__ import annotations

import numpy as np
import pytest
from meshmark.plugins.register.trimmed import _point_terms


def _explicit(model: str, P: np.ndarray, diff: np.ndarray):
    k = len(P)
    if model == "similarity":  # delta(y) = w x p + tau + sigma p
        J = np.zeros((k, 3, 7))
        J[:, 0, 1], J[:, 0, 2] = P[:, 2], -P[:, 1]
        J[:, 1, 0], J[:, 1, 2] = -P[:, 2], P[:, 0]
        J[:, 2, 0], J[:, 2, 1] = P[:, 1], -P[:, 0]
        J[:, :, 3:6] = np.eye(3)
        J[:, :, 6] = P
    else:  # delta(y) = D p + tau, D row-major
        J = np.zeros((k, 3, 12))
        for a in range(3):
            J[:, a, 3 * a:3 * a + 3] = P
            J[:, a, 9 + a] = 1.0
    J = J.reshape(3 * k, -1)
    return J.T @ J, J.T @ diff.reshape(-1)


@pytest.mark.parametrize("model", ["similarity", "affine"])
def test_closed_form_point_terms(model):
    rng = np.random.default_rng(3)
    P, diff = rng.normal(size=(500, 3)) * [1.0, 2.0, 0.5] + [0.3, -0.2, 1.0], rng.normal(size=(500, 3))
    A, b = _point_terms(model, P, diff)
    A_ref, b_ref = _explicit(model, P, diff)
    np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-12 * np.abs(A_ref).max())
    np.testing.assert_allclose(b, b_ref, rtol=0, atol=1e-12 * np.abs(b_ref).max())
    assert np.allclose(A, A.T)


def test_the_exact_polish_stops_once_settled():
    """A settled fit stops after a few exact steps (issue 14) at the pose the full eight steps reach."""
    from meshmark.plugins.geometry import icosphere
    from meshmark.plugins.register.icp import RegistrationError, RegistrationSettings, align

    V, F = icosphere(4)
    V = V * [1.0, 0.8, 0.6] + 0.3 * np.sin(3 * V)  # no symmetry
    rng = np.random.default_rng(0)
    moved = (V + rng.normal(scale=1e-3, size=V.shape)) @ np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]).T * 2 + 1
    settled = align(moved, F, V, F, allow_affine=False)
    full = align(moved, F, V, F, settings=RegistrationSettings(allow_affine=False, exact_settle=0.0))
    assert settled.converged and full.converged
    assert settled.iterations < full.iterations
    assert abs(settled.residual_rel - full.residual_rel) < 0.01 * full.residual_rel
    assert np.abs(settled.matrix - full.matrix).max() < 1e-3
    with pytest.raises(RegistrationError, match="exact_settle must be in"):
        align(moved, F, V, F, settings=RegistrationSettings(exact_settle=-1.0))
