"""Tests of surfmnet.evaluation.evaluate: the test-time precision of the feature network."""

import pytest
import torch

from surfmnet.evaluation.evaluate import set_inference_precision
from surfmnet.methods.surfmnet import SURFMNet, SurfmnetConfig


def test_inference_precision_applies_to_the_resmlp_network_only():
    resmlp = SURFMNet(SurfmnetConfig(in_dim=8, n_blocks=1, k_eig=10))
    set_inference_precision(resmlp, "bf16")
    assert resmlp.autocast_dtype == torch.bfloat16
    set_inference_precision(resmlp, "float32")
    assert resmlp.autocast_dtype is None
    diffusion = SURFMNet(SurfmnetConfig(backbone="diffusion", in_dim=8, n_blocks=1, k_eig=10, width=8, out_dim=8,
                                        diffusion_k=10, n_samples=0))
    set_inference_precision(diffusion, "bf16")
    assert diffusion.autocast_dtype is None  # its spectral products stay float32
    with pytest.raises(ValueError, match="precision"):
        set_inference_precision(resmlp, "fp8")
