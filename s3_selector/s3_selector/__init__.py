"""Selector node: ranks rollout outcomes and streams the chosen clip (later issue)."""
