//! The rig: the firmware node on the host, fed by a simulated bridge.
