"""Analyses built on the model: workspace, inverse kinematics, wrench feasibility, trajectories."""
