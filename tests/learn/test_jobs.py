"""Training tasks in forked one-thread workers: same results as serial, models come back."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from nearcontact.learn.evaluate import label_table  # noqa: E402
from nearcontact.learn.jobs import FoldTask, TaskData, can_fork, run_tasks  # noqa: E402
from nearcontact.learn.train import input_tensor, train_model  # noqa: E402


def _tasks(table, cfg, keep_model):
    n = len(table["eps_mean"])
    data = {"sdf": TaskData(label_table(table, n), input_tensor(table, np.arange(n), cfg))}
    tasks = [
        FoldTask(key=(i,), label=f"t{i}", data="sdf", config=cfg.replace(seed=i),
                 train=np.arange(0, 60), val=np.arange(60, 72), test=np.arange(72, n),
                 keep_model=keep_model)
        for i in range(3)
    ]  # fmt: skip
    return tasks, data


@pytest.mark.skipif(not can_fork(), reason="needs fork")
def test_parallel_tasks_return_models_and_events(small_table, tiny_config):
    cfg = tiny_config(epochs=3, num_threads=1)
    tasks, data = _tasks(small_table, cfg, True)
    events = []
    par = run_tasks(tasks, data, jobs=2, report=events.append)
    ser = run_tasks(tasks, data, jobs=1)
    for p, s, t in zip(par, ser, tasks, strict=True):
        np.testing.assert_array_equal(p["pred"]["eps_mean"], s["pred"]["eps_mean"])
        assert p["history"]["loss"] == s["history"]["loss"]
        # a direct train_model call with the same rows predicts the same bits
        d = train_model(small_table, t.train, t.config, False, val_indices=t.val)
        np.testing.assert_array_equal(
            d.predict(small_table, t.test)["eps_mean"], s["pred"]["eps_mean"]
        )
        # the kept model, rebuilt in the parent from the worker's plain state, predicts
        # the same to float rounding: its parameters are fresh tensors, and oneDNN may
        # pick another kernel for another memory layout (seen: 1 of 24 values off by
        # 1e-8 relative on a 2-core AMX machine)
        a = p["result"].predict(small_table, np.arange(72, 96))["eps_mean"]
        np.testing.assert_allclose(a, s["pred"]["eps_mean"], rtol=1e-6, atol=0)
    labels = {e["label"] for e in events}
    assert labels == {"t0", "t1", "t2"}
    assert sum(1 for e in events if e.get("done")) == 3
    assert sum(1 for e in events if not e.get("done")) == 9  # one per epoch and task


def test_worker_error_propagates(small_table, tiny_config):
    from nearcontact.errors import InputShapeError

    cfg = tiny_config(epochs=1, num_threads=1)
    tasks, data = _tasks(small_table, cfg, False)
    tasks[1].train = np.array([0, 10_000])  # out of range
    with pytest.raises((InputShapeError, IndexError)):
        run_tasks(tasks, data, jobs=2)
