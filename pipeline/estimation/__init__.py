"""Ball state estimation (paper IV-C) and short-horizon prediction (IV-D)."""
