"""md4all.eval."""
