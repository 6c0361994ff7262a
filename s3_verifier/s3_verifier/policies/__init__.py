"""Tracking policies of the verifier."""
