"""A deterministic synthetic actor with ground truth, for tests and the demo."""
