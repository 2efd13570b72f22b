"""md4all.data."""
