"""The 3D operator console: Viser scene, control panels, swing-phase review, the app that owns the server."""
