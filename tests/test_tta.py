"""Tests of surfmnet.methods.tta: test-time adaptation changes the weights inside its block only,
lowers the pair's unsupervised loss, and the runtime table shows its cost apart."""

from __future__ import annotations

import copy

import pytest
import torch

from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig
from surfmnet.methods.train_data import ShapeTensors, sample_batch
from surfmnet.methods.tta import adapt, pair_seed


def _pair_tensors(perm_pair, k: int = 20) -> list[ShapeTensors]:
    to = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
    return [ShapeTensors(name=f"s{i}", feats=to(perm_pair[f"feats_{i}"]), evecs=to(perm_pair[f"evecs_{i}"][:, :k]),
                         mass=to(perm_pair[f"mass_{i}"]), evals=to(perm_pair[f"evals_{i}"][:k])) for i in (1, 2)]


def _model(**kw) -> SURFMNet:
    torch.manual_seed(0)
    return SURFMNet(SurfmnetConfig(**{"in_dim": 48, "n_blocks": 1, "k_eig": 20, "n_samples": 200, **kw})).eval()


def test_adapt_changes_the_weights_inside_the_block_and_restores_them_exactly(perm_pair):
    model = _model(activation="relu_bn", bn_running_stats=True)
    before = copy.deepcopy(model.state_dict())
    assert any("running_mean" in name for name in before)
    with adapt(model, _pair_tensors(perm_pair), steps=3, lr=1e-2, seed=1, batch_size=2, n_samples=200) as losses:
        assert len(losses) == 3 and not model.training
        changed = {name for name, value in model.state_dict().items() if not torch.equal(value, before[name])}
        assert any("running_mean" in name for name in changed)  # batch-norm statistics moved
        assert any(name.endswith("weight") for name in changed)
    for name, value in model.state_dict().items():
        assert torch.equal(value, before[name]), name
    assert not model.training and all(p.grad is None for p in model.parameters())

    model.train()
    with pytest.raises(RuntimeError, match="inside"):
        with adapt(model, _pair_tensors(perm_pair), steps=2, lr=1e-2, seed=1, n_samples=200):
            raise RuntimeError("inside")
    assert model.training  # the caller's mode, and the weights, after an error too
    for name, value in model.state_dict().items():
        assert torch.equal(value, before[name]), name


def test_adaptation_lowers_the_pairs_unsupervised_loss(perm_pair):
    model = _model()
    shapes = _pair_tensors(perm_pair)

    def pair_loss() -> float:
        g = torch.Generator().manual_seed(7)
        with torch.no_grad():
            return float(model.loss(sample_batch(shapes, 2, 200, g), generator=g)["total"])

    trained = pair_loss()
    with adapt(model, shapes, steps=6, lr=3e-3, seed=0, batch_size=2, n_samples=200) as losses:
        adapted = pair_loss()
    assert adapted < 0.9 * trained, (trained, adapted)  # on a fixed batch of the pair, sampled as in training
    assert len(losses) == 6 and all(loss > 0 for loss in losses)
    assert pair_loss() == trained  # restored


def test_adaptation_is_seeded_and_leaves_the_global_stream_alone(perm_pair):
    model, shapes = _model(), _pair_tensors(perm_pair)
    outs = []
    for _ in range(2):
        torch.manual_seed(123)
        with adapt(model, shapes, steps=2, lr=1e-3, seed=5, n_samples=200) as losses:
            outs.append((losses, [p.detach().clone() for p in model.parameters()]))
        after = torch.rand(3)
        torch.manual_seed(123)
        assert torch.equal(after, torch.rand(3))  # the caller's stream is where it was
    assert outs[0][0] == outs[1][0] and all(torch.equal(a, b) for a, b in zip(outs[0][1], outs[1][1]))
    with adapt(model, shapes, steps=0, lr=1e-3, seed=5) as losses:
        assert losses == []
    assert pair_seed(0, "a", "b") == pair_seed(0, "a", "b") != pair_seed(0, "b", "a") != pair_seed(1, "b", "a")
    with pytest.raises(ValueError, match="one pair"):
        with adapt(model, shapes[:1], steps=1, lr=1e-3, seed=0):
            pass


def test_runtime_table_gives_adaptation_its_own_column_only_when_a_method_adapts():
    from surfmnet.evaluation.report import build_runtime, paper_results

    paper = paper_results()
    plain = {"surfmnet_sub": {"pre-processing": 1.0, "training": 10.0, "testing": 0.1, "post-processing": None,
                              "total": 11.1}}
    assert "adaptation" not in build_runtime("d", "cpu", plain, paper)
    rows = {**plain, "surfmnet_sub_tta": {"pre-processing": 1.0, "training": 10.0, "adaptation": 0.5, "testing": 0.1,
                                          "post-processing": None, "total": 11.6}}
    table = build_runtime("d", "cpu", rows, paper)
    header = next(line for line in table.splitlines() if line.startswith("| Method"))
    assert header.split(" | ")[1:4] == ["pre-processing", "training", "adaptation"]
    lines = {line.split(" | ")[0]: line.split(" | ") for line in table.splitlines() if line.startswith("| ")}
    assert lines["| surfmnet_sub_tta (ours)"][3] == "0.5" and lines["| surfmnet_sub (ours)"][3] == "N/A"
    assert lines["| fmnet (paper)"][3] == "–"  # the paper adapted nothing
    assert all(len(cells) == len(header.split(" | ")) for cells in lines.values())
