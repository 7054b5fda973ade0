"""The precision option: resolution of `auto`, the config field, and what a run stores."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from grimgep import perf
from grimgep.perf import Precision, resolve_precision, torch_dtype
from grimgep.training import config as config_mod


def test_explicit_precisions_pass_through() -> None:
    assert resolve_precision("fp32", "cpu") == (Precision.fp32, "as asked")
    assert resolve_precision(Precision.bf16, "cpu") == (Precision.bf16, "as asked")
    assert torch_dtype("fp32") is torch.float32 and torch_dtype("bf16") is torch.bfloat16
    with pytest.raises(ValueError, match="resolved first"):
        torch_dtype("auto")
    with pytest.raises(ValueError):
        resolve_precision("fp16", "cpu")


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        ({"avx512f", "amx_bf16", "amx_tile"}, Precision.bf16),
        ({"avx512f", "avx512_bf16"}, Precision.fp32),
        (set(), Precision.fp32),
    ],
)
def test_auto_follows_the_cpu_matrix_units(monkeypatch, flags, expected) -> None:
    """`auto` is bf16 only with AMX-BF16; AVX-512 BF16 alone, or no flags at all, give fp32."""
    monkeypatch.setattr(perf, "cpu_flags", lambda: flags)
    monkeypatch.setattr(perf, "amx_granted", lambda: True)
    got, why = resolve_precision("auto", "cpu")
    assert got is expected
    assert why.startswith("auto: ") and ("AMX-BF16" in why)


def test_auto_on_this_machine_matches_its_flags() -> None:
    got, _ = resolve_precision("auto", "cpu")
    assert got is (Precision.bf16 if "amx_bf16" in perf.cpu_flags() and perf.amx_granted() else Precision.fp32)


def test_config_field_parses_and_old_configs_read_fp32() -> None:
    cfg = config_mod.tiny()
    cfg.precision = "bf16"
    cfg.validate()
    assert cfg.precision is Precision.bf16
    cfg.precision = "half"
    with pytest.raises(ValueError, match="precision must be one of"):
        cfg.validate()
    d = config_mod.to_dict(config_mod.tiny())
    assert d["precision"] == "auto"
    assert config_mod.from_dict(d).precision is Precision.auto
    del d["precision"]  # a config.json written before the option existed
    assert config_mod.from_dict(d).precision is Precision.fp32
    assert config_mod.paper().precision is Precision.fp32  # the paper's preset stays float32
    assert config_mod.quick().precision is Precision.auto


def test_auto_asks_for_what_a_run_stored() -> None:
    """A sweep's or a resume's `auto` agrees with the precision a run resolved it to, not with the other one."""
    given = config_mod.tiny()
    for stored in (Precision.fp32, Precision.bf16):
        assert config_mod.differences(dataclasses.replace(given, precision=stored), given) == {}
    diff = config_mod.differences(
        dataclasses.replace(given, precision=Precision.bf16), dataclasses.replace(given, precision=Precision.fp32)
    )
    assert diff == {"precision": (Precision.bf16, Precision.fp32)}
