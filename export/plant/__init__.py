"""elltio.export.plant."""
