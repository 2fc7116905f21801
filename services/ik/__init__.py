"""IK service: Pinocchio LM IK with phase-aware seeds and batch Cartesian paths (issue 3)."""
