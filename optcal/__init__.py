"""optcal: kinematic calibration of serial robots by the multi-hole (point-constraint) method."""

__version__ = "0.1.0"
