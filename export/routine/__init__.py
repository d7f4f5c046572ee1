"""elltio.export.routine."""
