"""Batch studies through the bench (compare, faults, sweep, bench, replay)."""
