"""Obstacle sources: the scene (YAML files and markers) and depth clouds."""

