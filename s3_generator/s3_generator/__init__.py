"""Generator node: turns prompt requests into N candidate human motions (issue 3)."""
