"""Camera sources behind one protocol (RealSense D455, recordings, test fakes)."""
