"""HDF5 files: result files (:mod:`.results`), run files (:mod:`.runfile`) and sweep
files (:mod:`.sweepfile`)."""
