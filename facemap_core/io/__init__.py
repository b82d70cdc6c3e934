"""Files in and out: video, landmarks, trajectories, labels (no mathematics)."""
