"""Fly an exported flock policy with onnxruntime and NumPy alone (no torch): the loop a robot team runs on board.

    flock-export pretrained:free_per_maddpg flock.onnx && python docs/examples/fly_onnx.py flock.onnx
"""
import sys

import numpy as np
import onnxruntime as ort

from flock_torchrl.deploy.observation import robot_observation  # NumPy only

session = ort.InferenceSession(sys.argv[1], providers=["CPUExecutionProvider"])
pos, vel = np.array([[-0.7, 0.7], [-0.7, 0.9], [-0.9, 0.7]]), np.zeros((3, 2))  # a start of the free scenario
target, no_obstacles = np.array([0.9, 0.95]), np.zeros((0, 2))
for step in range(60):  # 60 steps of dt = 0.1 s: one episode
    obs = np.stack([robot_observation(i, pos, vel, target, no_obstacles, no_obstacles, rho_c=0.2, rho_p=0.3)
                    for i in range(3)])  # each robot from what it measures and hears
    force = session.run(["action"], {"observation": obs[None]})[0][0]  # [3, 2], |F| <= 2
    vel = vel + force * 0.1  # unit mass, dt = 0.1 s: a stand-in for the robots' own dynamics
    vel *= np.minimum(1.0, 2.0 / np.maximum(np.linalg.norm(vel, axis=1, keepdims=True), 1e-9))  # |v| <= 2
    pos = pos + vel * 0.1
print("distance to the target per robot:", np.round(np.linalg.norm(pos - target, axis=1), 2))
