"""Getting landmarks and labels for a training take: keyframe propagation, automatic landmarks, label proposals."""
