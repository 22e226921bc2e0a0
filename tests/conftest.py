import os
import random

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

from flock_torchrl.hydra_app import CONFIG_PATH, setup

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(autouse=True)
def _deterministic_rngs():
    # TorchRL's PrioritizedSampler draws its CPU sample masses with np.random, so torch's seed alone leaves a
    # sampler test to the order xdist runs it in.
    torch.manual_seed(0)
    np.random.seed(0)
    random.seed(0)
    yield


@pytest.fixture
def compose_config():
    """Composes the real conf/ with overrides, as the CLI would (without running a job)."""
    setup()

    def _compose(*overrides: str):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=CONFIG_PATH, version_base="1.3"):
            return compose(config_name="config", overrides=list(overrides), return_hydra_config=False)

    yield _compose
    GlobalHydra.instance().clear()
