"""Measures of a refined track against real data (no truth): held-out fixes and their baselines."""
