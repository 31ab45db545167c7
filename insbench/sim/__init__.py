"""Simulation: reference trajectories, IMU grades and their error model, GNSS fixes, the seed
tree and the Allan deviation that checks the simulated noise."""
