"""orchardnav.report: the paper's evaluation end to end.

It turns imitation loops for every controller and their evaluation flights into the paper's
tables and figures: intervention rates per iteration and their t-tests, distance before a
failure on training and unseen rows and at higher speeds, processing time per frame, and the
histograms of the pilot's commands against each controller's predictions (`figures` draws the
figures from saved numbers, never from live objects).
"""
