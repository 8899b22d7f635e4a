"""Reads a shovel campaign file with h5py: checks the documented layout (docs/hdf5-schema.md) and that
the named runs hold the same channel values sample for sample."""
import sys
import h5py
import numpy as np

path, runs = sys.argv[1], sys.argv[2:]
CHANNELS = {"time": None, "sample_index": "1", "draft_force": "N", "vertical_force": "N",
            "lateral_force": "N", "bridge_temp": "degC", "sample_flags": "1", "rx_time": "s"}
with h5py.File(path, "r") as f:
    assert f.attrs["format"] == "shovel-campaign", f.attrs["format"]
    assert f.attrs["format_version"] == 1
    ref = None
    for r in runs:
        g = f["runs"][r]
        n = g["time"].shape[0]
        assert n > 0, r
        for name, units in CHANNELS.items():
            ds = g[name]
            assert ds.ndim == 1 and ds.shape[0] == n, (r, name, ds.shape)
            assert ds.maxshape == (None,), (r, name, ds.maxshape)
            assert ds.compression == "gzip" and ds.shuffle, (r, name)
            u = ds.attrs["units"]
            if units is None:
                assert u.startswith("seconds since "), u
            else:
                assert u == units, (name, u)
            assert ds.attrs["long_name"]
            if name != "time":
                # `time` is attached as the dimension scale of every channel (H5DS).
                assert ds.dims[0][0].name.endswith("/time"), (name, ds.dims[0].keys())
        for a in ("run_id", "site", "date", "operator", "tool", "depth_setpoint_m", "speed_m_per_s",
                  "moisture_mean_pct_wet", "output_rate_hz", "firmware_version", "calibration_hash",
                  "filter_cutoff_hz", "frames_lost_a", "frames_lost_b", "source_digest"):
            assert a in g.attrs, (r, a)
        assert g.attrs["run_id"] == r
        assert g.attrs["output_rate_hz"] == 200.0
        assert abs(g.attrs["filter_cutoff_hz"] - 80.0) < 1e-9
        m = g["moisture"][:]
        assert len(m) == 2 and m["basis"][0].decode() == "wet", m
        assert abs(g.attrs["moisture_mean_pct_wet"] - np.mean(m["value_pct"])) < 1e-12
        frames = g["frames"]
        assert frames.dtype.names == ("t_ns", "id", "flags", "len", "data"), frames.dtype
        vals = {k: g[k][:] for k in ("sample_index", "draft_force", "vertical_force", "lateral_force", "bridge_temp")}
        t = g["time"][:]
        assert np.allclose(t, (vals["sample_index"] - vals["sample_index"][0]) / 200.0)
        if ref is None:
            ref = vals
        else:
            for k, v in vals.items():
                assert np.array_equal(v, ref[k], equal_nan=(k != "sample_index")), (r, k)
print(f"h5py: {len(runs)} runs of {path} match the schema and each other")
