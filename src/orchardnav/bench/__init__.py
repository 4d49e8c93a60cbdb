"""orchardnav.bench."""
