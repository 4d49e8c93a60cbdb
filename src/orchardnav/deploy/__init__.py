"""orchardnav.deploy."""
