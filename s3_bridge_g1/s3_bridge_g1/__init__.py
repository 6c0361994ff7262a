"""G1 bridge and the simulated G1 speaking unitree_hg LowCmd/LowState."""
