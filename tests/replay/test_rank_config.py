"""conf/replay/rank.yaml: the sampler's defaults come from its signature alone, and a typo fails at compose time."""
from __future__ import annotations

import inspect
import shutil
from pathlib import Path

import hydra
import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import ConfigCompositionException

from flock_torchrl.hydra_app import CONFIG_PATH, setup
from flock_torchrl.replay import RankBasedSampler

SIGNATURE = inspect.signature(RankBasedSampler.__init__).parameters


def _compose(config_dir: str | Path, *overrides: str):
    setup()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
            return compose(config_name="config", overrides=["replay=rank", *overrides])
    finally:
        GlobalHydra.instance().clear()


def test_the_yaml_writes_no_default_of_the_signature() -> None:
    sampler = yaml.safe_load((Path(CONFIG_PATH) / "replay" / "rank.yaml").read_text())["sampler"]
    for key in ("alpha", "beta", "eps", "reduction", "normalize_by", "_target_"):
        assert key not in sampler, key
    assert sampler["rerank_every"] == 100  # a choice of the training config, not a default


def test_composed_sampler_has_the_signature_defaults_and_builds() -> None:
    cfg = _compose(CONFIG_PATH)
    sampler = cfg.replay.sampler
    assert sampler._target_ == "flock_torchrl.replay.RankBasedSampler"
    for key in ("alpha", "beta", "eps", "reduction", "normalize_by"):
        assert sampler[key] == SIGNATURE[key].default, key
    assert type(sampler.alpha) is float and sampler.max_capacity == cfg.replay.capacity
    built = hydra.utils.instantiate(sampler)
    assert isinstance(built, RankBasedSampler) and built.rerank_every == 100 and built.alpha == 0.7


def test_overrides_apply_and_typos_or_bad_types_fail_at_compose_time() -> None:
    assert _compose(CONFIG_PATH, "replay.sampler.alpha=0.8", "replay.sampler.beta=0.3").replay.sampler.alpha == 0.8
    with pytest.raises(ConfigCompositionException, match="alpah"):
        _compose(CONFIG_PATH, "replay.sampler.alpah=0.8")
    with pytest.raises(ConfigCompositionException, match="alpha"):
        _compose(CONFIG_PATH, "replay.sampler.alpha=high")


def test_a_typo_in_the_yaml_fails_at_compose_time(tmp_path: Path) -> None:
    conf = tmp_path / "conf"
    shutil.copytree(CONFIG_PATH, conf)
    rank = conf / "replay" / "rank.yaml"
    rank.write_text(rank.read_text().replace("  rerank_every: 100", "  rerank_every: 100\n  alpah: 0.8"))
    with pytest.raises(ConfigCompositionException):
        _compose(conf)
