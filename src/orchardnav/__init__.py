"""orchardnav: vision-based quadrotor navigation in orchard rows by intervention-based imitation."""

__version__ = "0.1.0"
