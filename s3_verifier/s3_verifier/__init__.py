"""Verifier node: MuJoCo rollouts of references under the tracking policy (issue 5)."""
