"""Checks the gap table of a run: one gap at the given sample index with the given length, and the
time axis jumping over it (no interpolated samples)."""
import sys
import h5py
import numpy as np

path, run, start, missing = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
with h5py.File(path, "r") as f:
    g = f["runs"][run]
    gaps = g["gaps"][:]
    assert len(gaps) == 1 and gaps["start_index"][0] == start and gaps["missing"][0] == missing, gaps
    idx = g["sample_index"][:]
    assert start not in idx
    steps = np.diff(idx)
    assert steps.max() == missing + 1 and (steps == missing + 1).sum() == 1, steps.max()
    assert np.isnan(g["lateral_force"][:]).sum() == 1  # sample 200 lost only its frame B
print("gap table and time axis as expected")
