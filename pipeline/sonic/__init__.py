"""SONIC whole-body controller interface (paper V-D): wire protocol (pure) and ZMQ bridge (IO)."""
