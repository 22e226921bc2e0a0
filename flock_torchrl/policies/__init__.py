"""Non-learned policies: the Olfati-Saber flocking controller (the classical baseline) and a random policy."""
from flock_torchrl.policies.olfati_saber import OlfatiSaberController, perceived_obstacles
from flock_torchrl.policies.random_policy import RandomPolicy

__all__ = ["OlfatiSaberController", "RandomPolicy", "perceived_obstacles"]
