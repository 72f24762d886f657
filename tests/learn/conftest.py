"""Shared fixtures for the learning tests: small synthetic sample tables."""

from __future__ import annotations

import pytest

from nearcontact.learn.datasets import make_synthetic_table


@pytest.fixture(scope="session")
def small_table():
    """96 samples, 2 grids, SDF + wedge; labels a deterministic function of the SDF."""
    return make_synthetic_table(96, 2, n_objects=6, seed=1)


def _tiny_config(**over):
    from nearcontact.learn.train import TrainConfig

    kw = dict(epochs=3, batch_size=32, conv_channels=(4, 8, 8), hidden=16, num_threads=1, seed=0)
    kw.update(over)
    return TrainConfig(**kw)


@pytest.fixture(scope="session")
def tiny_config():
    """``tiny_config(**overrides) -> TrainConfig`` with a tiny, fast CNN."""
    return _tiny_config
