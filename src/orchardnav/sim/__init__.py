"""orchardnav.sim."""
