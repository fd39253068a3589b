"""Engine simulation model (physics), the plant and reference nodes, and data generation."""
