"""orchardnav.eval."""
