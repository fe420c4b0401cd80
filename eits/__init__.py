"""EITS head-posture toolkit: from Axivity .cwa recordings to head posture after DMEK."""

__version__ = "0.1.0"
