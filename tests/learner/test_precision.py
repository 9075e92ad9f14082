"""learner.precision "auto": bf16 only where the hardware has bf16 instructions (services/learner/precision.py)."""

from __future__ import annotations

import warnings

import pytest
import torch

from prior_common.config.learner import LearnerConfig
from services.learner import precision as P
from services.learner.envs.synthetic_env import SyntheticVecEnv
from services.learner.runner import LearnerRunner
from services.learner.serving.policy import autocast_context

from .helpers import small_config, small_runner

EPYC = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: fpu sse2 avx avx2 fma\n\n"
SAPPHIRE_RAPIDS = ("processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Platinum 8480+\n"
                   "flags\t\t: avx2 avx512f avx512_bf16 amx_bf16 amx_tile amx_int8\n\n")
COOPER_LAKE = "processor\t: 0\nmodel name\t: Intel Xeon 8380H\nflags\t\t: avx2 avx512f avx512_bf16\n\n"


@pytest.fixture
def cpu(monkeypatch):
    def pose_as(text: str) -> None:
        monkeypatch.setattr(P, "read_cpuinfo", lambda: text)
    return pose_as


def test_auto_picks_fp32_without_bf16_instructions(cpu):
    cpu(EPYC)
    assert P.resolve_precision("auto", "cpu") == "fp32"
    precision, why = P.precision_decision("auto", torch.device("cpu"))
    assert precision == "fp32" and "AMD EPYC" in why and "no AMX/AVX512-BF16" in why


@pytest.mark.parametrize("text", [SAPPHIRE_RAPIDS, COOPER_LAKE])
def test_auto_picks_bf16_with_amx_or_avx512_bf16(cpu, text):
    cpu(text)
    assert P.resolve_precision("auto", "cpu") == "bf16"


def test_explicit_bf16_on_a_cpu_without_bf16_instructions_warns_of_the_cost(cpu):
    cpu(EPYC)
    with pytest.warns(P.SlowPrecisionWarning) as record:
        assert P.resolve_precision("bf16", "cpu") == "bf16"
    message = str(record[0].message)
    assert "AMD EPYC" in message and "SLOWER" in message and "5.5x" in message


def test_explicit_bf16_with_amx_and_explicit_fp32_stay_and_do_not_warn(cpu):
    cpu(SAPPHIRE_RAPIDS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert P.resolve_precision("bf16", "cpu") == "bf16"
    for text in (EPYC, SAPPHIRE_RAPIDS):
        cpu(text)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert P.resolve_precision("fp32", "cpu") == "fp32"


def test_cpuinfo_parsing_reports_model_and_relevant_flags():
    info = P.parse_cpuinfo(SAPPHIRE_RAPIDS + SAPPHIRE_RAPIDS.replace("processor\t: 0", "processor\t: 1"))
    assert info.model == "Intel(R) Xeon(R) Platinum 8480+"
    assert info.reported_flags == ["avx2", "avx512f", "avx512_bf16", "amx_tile", "amx_bf16", "amx_int8"]
    assert P.parse_cpuinfo("").model  # some name even without /proc/cpuinfo


def test_the_config_default_is_auto_and_explicit_values_still_validate():
    assert LearnerConfig().precision == "auto"
    assert LearnerConfig(precision="fp32").precision == "fp32"
    assert LearnerConfig(precision="bf16").precision == "bf16"


def test_autocast_context_resolves_auto(cpu):
    cpu(EPYC)
    with autocast_context("cpu", "auto"):
        assert not torch.is_autocast_enabled("cpu")
    cpu(SAPPHIRE_RAPIDS)
    with autocast_context("cpu", "auto"):
        assert torch.is_autocast_enabled("cpu")


@pytest.mark.parametrize("text,expected", [(EPYC, "fp32"), (SAPPHIRE_RAPIDS, "bf16")])
def test_runner_resolves_auto_for_its_algorithm(cpu, text, expected):
    cpu(text)
    runner = small_runner(num_envs=4, depth=False, precision="auto")
    assert runner.cfg.precision == expected
    assert runner.alg.precision == expected
    assert runner.alg.use_mixed_precision is (expected == "bf16")
    assert runner.policy.precision == expected


def test_runner_prints_the_chosen_precision(cpu, capsys):
    cpu(EPYC)
    LearnerRunner(SyntheticVecEnv(4, depth_shape=None, seed=0), small_config(use_depth=False, precision="auto"),
                  print_progress=True)
    assert "[learner] precision fp32 (auto: AMD EPYC has no AMX/AVX512-BF16)" in capsys.readouterr().out
