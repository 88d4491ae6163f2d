"""eh_core."""
