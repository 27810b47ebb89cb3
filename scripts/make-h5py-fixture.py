"""Writes tests/data/h5py-8/: a particle state of 8^3 particles as another code would
hand it over, written by h5py (the HDF5 C library) in SWIFT's style (BoxSize as three
values, float32, chunked and deflate-compressed datasets), and the same arrays as .npy
files, so that the test can compare sphturb's HDF5 reader with its .npy reader.
Run once: python3 scripts/make-h5py-fixture.py (h5py 3, numpy 2)."""
import h5py
import numpy as np

rng = np.random.default_rng(20261217)
n = 8**3
L = 2 * np.pi
x = (rng.random((n, 3)) * L).astype(np.float32)
x = np.minimum(x, np.float32(L) * np.float32(0.9999999))  # strictly inside [0, L)
v = (0.05 * rng.standard_normal((n, 3))).astype(np.float32)
with h5py.File("tests/data/h5py-8/state.hdf5", "w") as f:
    h = f.create_group("Header")
    h.attrs["BoxSize"] = np.array([L, L, L])
    h.attrs["NumPart_ThisFile"] = np.array([n, 0, 0, 0, 0, 0], dtype=np.uint32)
    h.attrs["Time"] = 0.0
    g = f.create_group("PartType0")
    for name, a in [("Coordinates", x), ("Velocities", v)]:
        g.create_dataset(name, data=a, chunks=(128, 3), compression="gzip", shuffle=True)
    g.create_dataset("ParticleIDs", data=np.arange(n, dtype=np.uint64))
np.save("tests/data/h5py-8/x.npy", x)
np.save("tests/data/h5py-8/v.npy", v)
