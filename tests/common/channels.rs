//! The observers' channels as the tests expect them, written out once: a
//! change to either the recorder's or the viewer's channels fails the tests
//! that hold a file or a live session against these.

/// Every channel either a recording or the live view carries, and its schema.
pub const SCHEMAS: [(&str, &str); 14] = [
    ("/arm/state", "polyarm.v1.State"),
    ("/planner/setpoint", "polyarm.v1.Setpoint"),
    ("/ik/reference", "polyarm.v1.Reference"),
    ("/safety/command", "polyarm.v1.Command"),
    ("/arm/trace", "polyarm.v1.Trace"),
    ("/planner/tracking", "polyarm.v1.Tracking"),
    ("/derived/latency", "polyarm.v1.Latency"),
    ("/derived/qp", "polyarm.v1.Qp"),
    ("/derived/margins", "polyarm.v1.Margins"),
    ("/derived/joint_velocity", "polyarm.v1.JointVelocity"),
    ("/scene/world", "foxglove.SceneUpdate"),
    ("/scene/arm", "foxglove.SceneUpdate"),
    ("/tf", "foxglove.FrameTransform"),
    ("/live/stats", "polyarm.v1.ViewerStats"),
];

/// In the file alone: the wire messages the viewer only draws and plots from.
pub const FILE_ONLY: [&str; 4] = [
    "/arm/trace",
    "/ik/reference",
    "/planner/setpoint",
    "/safety/command",
];

/// In the live view alone: the viewer's own counts.
pub const LIVE_ONLY: [&str; 1] = ["/live/stats"];

/// The schema of each channel of a recording, as the reference reader
/// reports them (`{topic: schema name}`).
pub fn recording_schemas() -> serde_json::Value {
    SCHEMAS
        .iter()
        .filter(|(t, _)| !LIVE_ONLY.contains(t))
        .map(|(t, s)| (t.to_string(), serde_json::Value::from(*s)))
        .collect::<serde_json::Map<_, _>>()
        .into()
}
