"""Retargeter node and retargeters: human candidates to 50 Hz G1 references."""
