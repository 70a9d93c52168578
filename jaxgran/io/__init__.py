"""Layer 5: run files (HDF5, resumable), ParaView export (XDMF/VTU) and figures (PNG)."""

from .hdf5 import RunWriter, SavedRun, load, saved_times

__all__ = ["RunWriter", "SavedRun", "load", "saved_times"]
