"""What trajectories drive: Eq. 1 shape-key mapping, another appearance model, the default head (§3.2, §3.3)."""
