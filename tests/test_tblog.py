import sys

import pytest
import torch

from introspect.tblog import CHOREOGRAPHER_TAGS, HINT, TensorBoardLog


def _read_back(log_dir):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir))
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_scalars_are_read_back_from_the_event_file(tmp_path):
    pytest.importorskip("tensorboard")
    with TensorBoardLog(tmp_path / "tb") as tb:
        assert tb.available and tb.hint() == HINT.format(logdir=tmp_path / "tb")
        for step in (1, 2, 3):
            tb.scalars({"train/success": step % 2, "train/reward": -1.5 + step, "value/approach": torch.tensor(0.25),
                        "value/grasp": None if step == 2 else 0.5}, step)
        tb.scalar("eval/success", float("nan"), 3)  # not a number: skipped, like None
    assert not tb.available  # closed
    curves = _read_back(tmp_path / "tb")
    assert curves["train/success"] == [(1, 1.0), (2, 0.0), (3, 1.0)]
    assert curves["train/reward"] == [(1, -0.5), (2, 0.5), (3, 1.5)]
    assert curves["value/approach"] == [(s, 0.25) for s in (1, 2, 3)]
    assert curves["value/grasp"] == [(1, 0.5), (3, 0.5)]
    assert "eval/success" not in curves


def test_a_resumed_run_hides_the_replayed_steps(tmp_path):
    pytest.importorskip("tensorboard")
    with TensorBoardLog(tmp_path) as tb:  # killed after logging steps 1..4; its checkpoint was at step 2
        for step in range(1, 5):
            tb.scalar("train/reward", 10.0 + step, step)
    with TensorBoardLog(tmp_path, purge_step=3) as tb:  # resumed: steps 3.. again
        for step in range(3, 6):
            tb.scalar("train/reward", float(step), step)
    assert _read_back(tmp_path)["train/reward"] == [(1, 11.0), (2, 12.0), (3, 3.0), (4, 4.0), (5, 5.0)]


def test_without_tensorboard_every_method_is_a_no_op(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails as if not installed
    tb = TensorBoardLog(tmp_path / "tb")
    assert not tb.available and "introspect[tensorboard]" in tb.hint()
    for tag in CHOREOGRAPHER_TAGS:
        tb.scalar(tag, 1.0, 1)
    tb.scalars({"train/success": 1}, 2)
    tb.flush()
    tb.close()
    assert not (tmp_path / "tb").exists()


def test_disabled_writes_nothing(tmp_path):
    with TensorBoardLog(tmp_path / "tb", enabled=False) as tb:
        tb.scalar("train/success", 1.0, 1)
    assert not tb.available and not (tmp_path / "tb").exists()
