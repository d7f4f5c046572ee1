"""elltio fitting package."""
