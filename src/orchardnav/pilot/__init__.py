"""orchardnav.pilot."""
