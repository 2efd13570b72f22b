"""md4all.methods."""
