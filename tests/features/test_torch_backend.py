"""The torch signed distance backend equals the numpy path (CPU; CUDA when present)."""

from __future__ import annotations

import numpy as np
import pytest

import nearcontact as nc
from nearcontact.conventions import make_transform, rpy_to_matrix

torch = pytest.importorskip("torch")

from nearcontact.features.torch_backend import (  # noqa: E402
    TorchHandKinematics,
    TorchSDF,
    signed_distance_feature_torch,
)
from tests.features._hands import paddle_hand  # noqa: E402


def _poses(n, seed=0, spread=0.08):
    rng = np.random.default_rng(seed)
    return np.stack(
        [
            make_transform(
                rpy_to_matrix(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-spread, spread, 3)
            )
            for _ in range(n)
        ]
    )


@pytest.fixture(scope="module")
def cone():
    return nc.prepare_object("cone-m", voxel_size=0.003, extent=0.4)


def test_query_equals_numpy_including_outside(cone):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-0.3, 0.3, (5000, 3))  # some outside the 0.4 m volume
    ref = cone.sdf.query(pts)
    got = TorchSDF(cone.sdf).query(pts).numpy()
    np.testing.assert_allclose(got, ref, atol=1e-5)


def test_feature_equals_numpy_paddle(cone):
    hand = paddle_hand(res=6)
    T = _poses(9)
    q = np.random.default_rng(2).uniform(0, 0.05, (9, 1))
    ref = nc.signed_distance_feature(hand, cone.sdf, T, q)
    got = signed_distance_feature_torch(hand, cone.sdf, T, q).numpy()
    np.testing.assert_allclose(got, ref, atol=1e-5)


@pytest.mark.parametrize("name", ["barrett", "pr2", "shadow"])
def test_feature_equals_numpy_builtin(cone, name):
    hand = nc.load_hand(name)
    rng = np.random.default_rng(4)
    lo, hi = hand.dof_limits.T
    q = rng.uniform(lo, hi, (5, hand.n_dof))
    T = _poses(5, seed=5, spread=0.1)
    ref = nc.signed_distance_feature(hand, cone.sdf, T, q)
    kin = TorchHandKinematics(hand)
    np.testing.assert_allclose(
        kin.forward_kinematics(q).numpy(), hand.forward_kinematics(q), atol=1e-12
    )
    got = signed_distance_feature_torch(kin, TorchSDF(cone.sdf), T, q).numpy()
    np.testing.assert_allclose(got, ref, atol=1e-5)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_cuda_matches_cpu(cone):  # pragma: no cover - needs a GPU
    hand = nc.load_hand("barrett")
    T = _poses(64)
    q = np.zeros((64, hand.n_dof))
    cpu = nc.signed_distance_feature(hand, cone.sdf, T, q)
    gpu = signed_distance_feature_torch(
        TorchHandKinematics(hand, "cuda"), TorchSDF(cone.sdf, "cuda"), T, q
    )
    np.testing.assert_allclose(gpu.cpu().numpy(), cpu, atol=1e-5)
