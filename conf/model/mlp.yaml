# "Three fully connected layers of 64 units", read as in openai/maddpg: two hidden layers of 64 + a linear output.
name: mlp  # one MLP per robot over its flat observation (the paper); model=deepsets: one set network for all
actor:
  depth: 2
  num_cells: 64
  activation: relu
critic:
  depth: 2
  num_cells: 64
  activation: relu
