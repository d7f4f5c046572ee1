"""elltio pipeline package."""
