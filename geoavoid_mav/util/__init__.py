"""Small helpers with no other home (atomic file writes)."""
