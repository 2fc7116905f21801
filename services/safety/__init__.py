"""The safety service (see its issue; the CLI exists so the stack's layout is complete)."""
