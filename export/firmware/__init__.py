"""elltio.export.firmware."""
