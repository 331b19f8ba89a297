"""The runtime: one owner of pipeline state, three loops, backends, recording, safety."""
