"""md4all.geometry."""
