"""Hydra schemas and validation of composed configs."""
from flock_torchrl.config.schema import Config, register_configs
from flock_torchrl.config.validate import validate_config

__all__ = ["Config", "register_configs", "validate_config"]
