"""Getting landmarks and labels for a training take: keyframe propagation, automatic landmarks, label proposals,
and the recording protocol (its prompts, sheet and video, and a recording aligned to it)."""
