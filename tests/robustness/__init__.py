"""Robustness: malformed inputs, interrupted runs, training faults, determinism, properties and edge cases."""
