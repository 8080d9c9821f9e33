"""RED-format datasets: the on-disk format, the generator, readers, export and checks.

See :mod:`redsim.dataset.format` for the layout. Readers of our format and of the
original RED layout share one interface (:class:`~redsim.dataset.readers.DatasetReader`),
so real RED data runs through the same simulator.
"""

from redsim.dataset.readers import DatasetReader, open_dataset

__all__ = ["DatasetReader", "open_dataset"]
