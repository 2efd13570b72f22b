"""md4all: robust monocular depth estimation in all conditions (ICCV 2023), re-implemented."""

__version__ = "0.1.0"
