"""eh_models."""
