"""orchardnav.models."""
