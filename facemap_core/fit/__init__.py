"""Fitting the model to video: detection, AAM search, tracking, refinement, projection (§3.2)."""
