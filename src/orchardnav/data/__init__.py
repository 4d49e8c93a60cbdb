"""orchardnav.data."""
