"""md4all.viz."""
