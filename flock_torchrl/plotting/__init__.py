"""Figures of episodes: trajectory plots (paper Fig. 10) and animated GIFs. Headless (Agg) only."""
from flock_torchrl.plotting.animation import render_episode_frames, save_episode_gif
from flock_torchrl.plotting.episode_data import EpisodeTrace, episode_trace
from flock_torchrl.plotting.trajectory import plot_trajectories

__all__ = ["plot_trajectories", "save_episode_gif", "render_episode_frames", "episode_trace", "EpisodeTrace"]
