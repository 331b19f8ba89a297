"""CyboRacket operator console: runtime loops, recording, Viser scene, HTTP API and the CLI."""
