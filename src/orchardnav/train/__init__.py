"""orchardnav.train."""
