"""Retargeter node: candidates to 50 Hz G1 references (issue 4)."""
