"""Model shapes, specs and the baselines."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nearcontact.errors import ConfigError  # noqa: E402
from nearcontact.learn.models import (  # noqa: E402
    ConstantPredictor,
    GraspCNN,
    JointPoseMLP,
    build_model,
    conv_output_hw,
    pose_inputs,
)


@pytest.mark.parametrize("channels", [2, 7, 15])
@pytest.mark.parametrize("hw,rays", [((20, 20), 1), ((600, 20), 30)])
@pytest.mark.parametrize("task,n_out", [("regression", 2), ("classification", 1)])
def test_cnn_shapes(channels, hw, rays, task, n_out):
    m = GraspCNN(channels, hw, task, conv_channels=(4, 8, 8), hidden=16)
    assert m.spec["rays_per_point"] == rays
    assert conv_output_hw(hw, rays) == (5, 5)
    y = m(torch.zeros(3, channels, *hw))
    assert y.shape == (3, n_out)
    assert m.conv[-2].out_channels == 8 and m.dense[1].in_features == 8 * 5 * 5


def test_default_architecture_layers():
    m = GraspCNN(7, (20, 20))
    convs = [x for x in m.conv if isinstance(x, torch.nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 64, 64]
    assert [c.stride for c in convs] == [(1, 1), (2, 2), (2, 2)]
    lin = [x for x in m.dense if isinstance(x, torch.nn.Linear)]
    assert [(lay.in_features, lay.out_features) for lay in lin] == [(1600, 128), (128, 2)]
    w = GraspCNN(7, (600, 20))
    assert w.conv[0].kernel_size == (30, 1) and w.conv[0].stride == (30, 1)


def test_spec_round_trip_and_errors():
    m = GraspCNN(2, (20, 20), "classification", conv_channels=(4, 8, 8), hidden=16)
    m2 = build_model(m.spec)
    m2.load_state_dict(m.state_dict())
    x = torch.randn(2, 2, 20, 20)
    assert torch.equal(m(x), m2(x))
    with pytest.raises(ConfigError, match="unknown model kind"):
        build_model({"kind": "ResNet"})
    with pytest.raises(ConfigError, match="task"):
        GraspCNN(2, (20, 20), "ranking")
    with pytest.raises(ConfigError, match="rays_per_point"):
        GraspCNN(2, (25, 20), rays_per_point=30)


def test_pose_inputs_and_mlp():
    T = np.tile(np.eye(4), (4, 1, 1))
    T[:, :3, 3] = [[1, 2, 3]] * 4
    q = np.arange(8.0).reshape(4, 2)
    x = pose_inputs(T, q)
    assert x.shape == (4, 11)
    np.testing.assert_array_equal(x[0], [0, 1, 1, 2, 3, 1, 0, 0, 0, 1, 0])
    m = JointPoseMLP(11, "regression")
    m.set_input_stats(x)
    assert m(torch.from_numpy(x)).shape == (4, 2)


def test_constant_predictor():
    y = np.array([[1.0, 2.0], [3.0, 6.0]])
    np.testing.assert_array_equal(ConstantPredictor().fit(y).predict(3), [[2.0, 4.0]] * 3)
    with pytest.raises(ConfigError):
        ConstantPredictor().predict(1)
