"""Loaders for the small public dataset excerpts in ``../shared/realdata`` (tests and benchmarks)."""

from eh_core.realdata.panoptic import PanopticData, load_panoptic
from eh_core.realdata.shelf_campus import ShelfCampusData, load_campus, load_shelf

__all__ = ["PanopticData", "ShelfCampusData", "load_campus", "load_panoptic", "load_shelf"]
