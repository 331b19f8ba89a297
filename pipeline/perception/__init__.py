"""Onboard RGB-D perception (paper IV-A, IV-B): detection, filtering, tracking, depth, back-projection."""
