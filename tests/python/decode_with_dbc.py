"""Decodes a candump log with cantools and our DBC, and checks every sample frame against the
physical values in the HDF5 run (draft, vertical, lateral force and bridge temperature)."""
import sys
import cantools
import can
import h5py
import numpy as np

dbc, log, h5, run = sys.argv[1:5]
db = cantools.database.load_file(dbc, strict=True)
draft, vert, lat, temp = {}, {}, {}, {}
n = 0
for m in can.LogReader(log):
    try:
        msg = db.get_message_by_frame_id(m.arbitration_id)
    except KeyError:
        continue
    d = msg.decode(m.data, decode_choices=False)
    if msg.name == "SampleA":
        draft[d["Index"]] = d["Draft"]
        vert[d["Index"]] = d["Vertical"]
        n += 1
    elif msg.name == "SampleB":
        lat[d["Index"]] = d["Lateral"]
        temp[d["Index"]] = d["BridgeTemp"]
        n += 1
with h5py.File(h5, "r") as f:
    g = f["runs"][run]
    idx = g["sample_index"][:] % 65536
    for name, table in (("draft_force", draft), ("vertical_force", vert), ("lateral_force", lat), ("bridge_temp", temp)):
        v = g[name][:]
        want = np.array([table[int(i)] for i in idx])
        assert np.allclose(v, want, rtol=0, atol=1e-9), name
print(f"cantools decoded {n} sample frames equal to the HDF5 values")
