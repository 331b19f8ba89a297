"""CyboRacket's method: perception, estimation, planning and the SONIC interface (pure numpy core)."""
