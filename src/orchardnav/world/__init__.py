"""orchardnav.world."""
