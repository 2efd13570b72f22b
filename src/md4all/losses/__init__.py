"""md4all.losses."""
