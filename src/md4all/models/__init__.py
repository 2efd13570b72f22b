"""md4all.models."""
