"""Interception planning, swing state machine and task-space targets (paper V-A to V-C)."""
