"""The training device and its precision: CUDA or CPU, whether it computes bfloat16 natively, and a
readable description of it for logs and checkpoints.

Details: ``docs/design/methods_training.md``.
"""

from __future__ import annotations

import re
from pathlib import Path

import torch

#: training precision -> autocast dtype of the descriptor network (``auto``: :func:`resolve_precision`)
PRECISIONS = {"float32": None, "bf16": torch.bfloat16}
PRECISION_CHOICES = ("auto", *PRECISIONS)


def pick_device(requested: str = "auto") -> torch.device:
    """``auto``: CUDA when available, else CPU."""
    if requested == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if requested == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("device 'cuda' requested but torch.cuda.is_available() is False")
    return torch.device(requested)


def native_bf16(device: torch.device, cpuinfo: str | None = None) -> bool:
    """Whether ``device`` computes bfloat16 matrix products in hardware: a CUDA GPU that supports
    bf16, or a CPU with AVX512-BF16 or AMX-BF16 (``cpuinfo``: the text of ``/proc/cpuinfo``, read
    when None). Elsewhere bf16 is emulated, many times slower than float32."""
    if device.type == "cuda":
        return bool(torch.cuda.is_bf16_supported())
    if device.type != "cpu":
        return False
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text()
        except OSError:
            return False
    return re.search(r"\b(avx512_bf16|amx_bf16)\b", cpuinfo) is not None


def resolve_precision(requested: str, device: torch.device) -> str:
    """``auto`` -> ``bf16`` where :func:`native_bf16`, else ``float32``; other values unchanged."""
    if requested not in PRECISION_CHOICES:
        raise ValueError(f"precision must be one of {PRECISION_CHOICES}, got {requested!r}")
    if requested != "auto":
        return requested
    return "bf16" if native_bf16(device) else "float32"


def describe_device(device: torch.device) -> str:
    """Human-readable device: GPU name, or CPU model and the threads torch uses."""
    if device.type == "cuda":
        return f"cuda ({torch.cuda.get_device_name(device)})"
    model = ""
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), "")
    except OSError:
        pass
    import platform

    return f"cpu ({model or platform.processor() or 'unknown'}, {torch.get_num_threads()} threads)"
