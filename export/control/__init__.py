"""elltio.export.control."""
