"""orchardnav.data: the flight dataset: schema, crash-safe recorder, reader, importers.

Torch datasets are in ``orchardnav.data.torch``, augmentation in ``orchardnav.data.augment``.
"""

from orchardnav.data.reader import FlightDataset
from orchardnav.data.recorder import Recorder
from orchardnav.data.schema import FORMAT_VERSION, EpisodeInfo, EpisodeMeta

__all__ = ["FORMAT_VERSION", "EpisodeInfo", "EpisodeMeta", "FlightDataset", "Recorder"]
