"""elltio capture package."""
