"""`learner.precision`: "auto" (the default) picks bf16 autocast only where the hardware runs it fast.

bf16 autocast pays off on a CUDA GPU with native bf16 (compute capability 8.0 on: Ampere and later)
and on CPUs with bf16 matrix instructions: AMX (`amx_bf16`, `amx_tile`) or AVX-512 BF16
(`avx512_bf16`). Elsewhere oneDNN emulates bf16 with conversions around fp32 kernels, and the
update gets several times slower instead of faster (measured: 5.5x slower PPO update on an AMD
EPYC with AVX2 only, 1.6x faster on a machine with AMX). So "auto" resolves to fp32 there, and an
explicit "bf16" on such a CPU still runs, with a warning that names the CPU and the cost.

The CPU's model name and flags come from /proc/cpuinfo through `read_cpuinfo` alone, so that a test
replaces that one function to pose as any CPU.
"""

from __future__ import annotations

import platform
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import torch

BF16_CPU_FLAGS = ("amx_bf16", "amx_tile", "avx512_bf16")
REPORTED_CPU_FLAGS = ("avx", "avx2", "fma", "avx512f", "avx512bw", "avx512_vnni", "avx512_bf16", "avx512_fp16",
                      "amx_tile", "amx_bf16", "amx_int8", "amx_fp16")
SLOW_BF16_COST = "measured 5.5x slower PPO update on an AMD EPYC without AVX-512"


class SlowPrecisionWarning(UserWarning):
    """bf16 autocast asked for on hardware that emulates it."""


@dataclass(frozen=True)
class CpuInfo:
    model: str
    flags: frozenset[str]

    @property
    def has_bf16_instructions(self) -> bool:
        return any(flag in self.flags for flag in BF16_CPU_FLAGS)

    @property
    def reported_flags(self) -> list[str]:
        """The flags that matter for the learner's speed, in REPORTED_CPU_FLAGS' order."""
        return [flag for flag in REPORTED_CPU_FLAGS if flag in self.flags]


def read_cpuinfo() -> str:
    """The text of /proc/cpuinfo; empty where there is none (macOS, Windows)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            return f.read()
    except OSError:
        return ""


def parse_cpuinfo(text: str) -> CpuInfo:
    """Model name and flags of the first processor block (x86 `model name`/`flags`, Arm `Features`)."""
    model, flags = "", ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key == "model name" and not model:
            model = value.strip()
        elif key in ("flags", "features") and not flags:
            flags = value
        elif not line.strip() and model and flags:
            break
    return CpuInfo(model=model or platform.processor() or platform.machine() or "unknown CPU",
                   flags=frozenset(flags.split()))


def cpu_info() -> CpuInfo:
    return parse_cpuinfo(read_cpuinfo())


def cuda_has_native_bf16(device: torch.device) -> bool:
    return torch.cuda.is_available() and torch.cuda.get_device_capability(device) >= (8, 0)


def precision_decision(requested: str, device: torch.device | str) -> tuple[str, str]:
    """(the precision to run, why): "auto" resolved by the rules of the module docstring."""
    device = torch.device(device)
    if requested == "bf16":
        warn_if_slow(device)
    if requested != "auto":
        return requested, "requested"
    if device.type == "cuda":
        if cuda_has_native_bf16(device):
            return "bf16", f"auto: {torch.cuda.get_device_name(device)} has native bf16"
        return "fp32", f"auto: {torch.cuda.get_device_name(device)} has no native bf16 (compute capability < 8.0)"
    if device.type != "cpu":
        return "fp32", f"auto: {device.type} device"
    info = cpu_info()
    if info.has_bf16_instructions:
        found = "/".join(f for f in BF16_CPU_FLAGS if f in info.flags)
        return "bf16", f"auto: {info.model} has {found}"
    return "fp32", f"auto: {info.model} has no AMX/AVX512-BF16"


def warn_if_slow(device: torch.device | str) -> None:
    """SlowPrecisionWarning for bf16 asked for on a CPU without bf16 instructions."""
    if torch.device(device).type != "cpu":
        return
    info = cpu_info()
    if not info.has_bf16_instructions:
        warnings.warn(f"bf16 autocast on {info.model}, which has no AMX or AVX512-BF16 instructions: it is emulated "
                      f"and several times SLOWER than fp32 ({SLOW_BF16_COST}); use --precision auto or fp32",
                      SlowPrecisionWarning, stacklevel=4)


def resolve_precision(requested: str, device: torch.device | str) -> str:
    """"fp32" or "bf16" for learner.precision `requested` ("auto", "fp32", "bf16") on `device`."""
    return precision_decision(requested, device)[0]


def with_resolved_precision(cfg, device: torch.device | str, log: Callable[[str], None] | None = None):
    """A copy of the LearnerConfig `cfg` with its precision resolved, so everything downstream (the
    algorithm's autocast and GradScaler switch, the checkpoint's learner_config) sees the precision
    that actually runs; `log` gets one line that says which and why."""
    precision, why = precision_decision(cfg.precision, device)
    if log is not None:
        log(f"[learner] precision {precision} ({why})")
    return cfg.model_copy(update={"precision": precision})
