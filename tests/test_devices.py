"""Tests of surfmnet.methods.devices: bf16 precision only where the hardware computes it."""

from __future__ import annotations

import pytest
import torch

from surfmnet.methods.devices import native_bf16, resolve_precision


def test_auto_precision_is_bf16_only_where_the_hardware_has_it():
    cpu = torch.device("cpu")
    assert native_bf16(cpu, cpuinfo="flags\t: fpu sse avx2 fma") is False
    assert native_bf16(cpu, cpuinfo="flags\t: fpu avx512f avx512_bf16 avx512_vnni") is True
    assert native_bf16(cpu, cpuinfo="flags\t: fpu amx_bf16 amx_tile") is True
    assert resolve_precision("float32", cpu) == "float32" and resolve_precision("bf16", cpu) == "bf16"
    assert resolve_precision("auto", cpu) == ("bf16" if native_bf16(cpu) else "float32")
    with pytest.raises(ValueError, match="precision"):
        resolve_precision("fp8", cpu)
