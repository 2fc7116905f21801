"""Shared pieces of the feeding stack: message contract, key expressions, config, robot model."""
