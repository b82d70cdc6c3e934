"""The person-specific appearance model (§2) and its action-specific modes (§3.1, §3.2)."""
