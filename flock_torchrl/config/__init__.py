"""Hydra schemas, the algorithm's settings, and validation of composed configs."""
from flock_torchrl.config.maddpg import MADDPGConfig, NoiseConfig
from flock_torchrl.config.schema import Config, register_configs
from flock_torchrl.config.validate import validate_config

__all__ = ["Config", "MADDPGConfig", "NoiseConfig", "register_configs", "validate_config"]
