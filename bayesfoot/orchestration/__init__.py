"""Many fits at once, above single-fit inference: batch fits (files x postures x bands) and simulation-based
calibration, as Dask tasks with resumable manifests. A single fit (:mod:`bayesfoot.inference`) knows nothing
of clusters."""
