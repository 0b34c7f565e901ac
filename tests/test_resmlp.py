"""Tests of surfmnet.networks.resmlp: equivariance, block structure, identity start."""

from __future__ import annotations

import pytest
import torch
from helpers import torch_pair

from surfmnet.fmap.layer import project, solve_fmap
from surfmnet.networks.resmlp import DescriptorNet, ResidualBlock

torch.set_num_threads(1)




@pytest.mark.parametrize("activation", ["elu", "relu_bn"])
@pytest.mark.parametrize("train", [True, False])
def test_descriptor_net_vertex_order_equivariant(activation, train):
    torch.manual_seed(0)
    net = DescriptorNet(16, n_blocks=3, activation=activation).double().train(train)
    x = torch.randn(2, 50, 16, dtype=torch.float64)
    perm = torch.randperm(50)
    y = net(x)
    assert y.shape == x.shape and torch.isfinite(y).all()
    torch.testing.assert_close(net(x[:, perm]), y[:, perm], rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError):
        net(torch.randn(2, 50, 15, dtype=torch.float64))


def test_residual_block_structure():
    blk = ResidualBlock(8, "relu_bn")
    assert isinstance(blk.act, torch.nn.ReLU) and len(list(blk.norm1.parameters())) == 2
    blk = ResidualBlock(8, "elu")
    assert isinstance(blk.act, torch.nn.ELU) and isinstance(blk.norm1, torch.nn.Identity)
    with pytest.raises(ValueError):
        ResidualBlock(8, "tanh")


def test_bottleneck_block_is_narrow_inside_and_keeps_the_stream_width():
    torch.manual_seed(0)
    blk = ResidualBlock(16, "relu_bn", hidden=6)
    assert blk.fc1.weight.shape == (6, 16) and blk.fc2.weight.shape == (16, 6)
    assert blk.norm1.bn.num_features == 6 and blk.norm2.bn.num_features == 16
    full = sum(p.numel() for p in ResidualBlock(16, "relu_bn").parameters())
    assert sum(p.numel() for p in blk.parameters()) < full / 2
    net = DescriptorNet(16, n_blocks=2, activation="relu_bn", hidden=6).double()
    x = torch.randn(2, 40, 16, dtype=torch.float64)
    perm = torch.randperm(40)
    torch.testing.assert_close(net(x[:, perm]), net(x)[:, perm], rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="hidden"):
        ResidualBlock(16, "elu", hidden=0)


@pytest.mark.parametrize("hidden", [None, 12])
@pytest.mark.parametrize("activation", ["elu", "relu_bn"])
def test_identity_init_reproduces_the_raw_descriptors_map_and_still_learns(perm_pair, activation, hidden):
    torch.manual_seed(0)
    t = torch_pair(perm_pair, torch.float32)
    feats = [t["feats_1"].abs(), t["feats_2"].abs()]  # SHOT-like: non-negative
    net = DescriptorNet(48, n_blocks=3, activation=activation, zero_init=True, hidden=hidden)
    out = net(feats[0])
    assert torch.equal(out, feats[0])  # exactly the input
    C_raw = solve_fmap(project(t["evecs_1"], t["mass_1"], feats[0]), project(t["evecs_2"], t["mass_2"], feats[1]))
    C_net = solve_fmap(project(t["evecs_1"], t["mass_1"], out), project(t["evecs_2"], t["mass_2"], net(feats[1])))
    assert torch.equal(C_net, C_raw)
    # the zero branch still gets gradients (it is not a dead start)
    net(feats[0]).square().sum().backward()
    grads = [p.grad for name, p in net.named_parameters() if p.grad is not None and p.grad.abs().sum() > 0]
    assert grads, "no parameter receives a gradient"



def test_state_dict_keys_are_the_checkpoints_layout():
    # checkpoints store these names: renaming a submodule would stop old checkpoints loading
    keys = set(DescriptorNet(8, n_blocks=2, activation="relu_bn").state_dict())
    assert {"blocks.1.fc1.weight", "blocks.1.fc2.bias", "blocks.0.norm2.bn.weight"} <= keys
