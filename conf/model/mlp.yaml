# One MLP per robot over its flat observation (the paper), actor and centralized critic alike. Their sizes
# (two hidden layers of 64, ReLU: "three fully connected layers of 64 units" read as openai/maddpg) are the
# defaults of flock_torchrl/modules/sizes.py; override them here or with model.actor.num_cells=128.
name: mlp  # model=deepsets: one set network for all robots
