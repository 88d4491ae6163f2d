"""Dagster wiring of the EgoHumans pipeline: partitions, assets, checks, sensors, IO manager, CLI."""
