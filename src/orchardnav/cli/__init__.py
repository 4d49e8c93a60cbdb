"""The `orchardnav` command line."""
