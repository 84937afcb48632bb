"""Shared, ROS-free contracts and helpers of the latent-policy graph (see docs/design.md)."""
