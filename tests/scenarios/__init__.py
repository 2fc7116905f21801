"""Ground-truth safety scenarios (issue #5): definitions, an in-process runner, a CLI."""
