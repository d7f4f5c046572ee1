"""elltio export package."""
