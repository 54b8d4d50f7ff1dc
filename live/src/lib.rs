//! The live view of a running stack (`polyarm run --live`, `polyarm view`):
//! an observer process that taps every topic of a namespace, as the
//! recorder does, and serves what it sees to Foxglove (or Lichtblick) over
//! the Foxglove WebSocket protocol, through the official `foxglove` SDK.
//!
//! What a viewer gets ([`channels`] lists every channel): the arm, the
//! obstacles, the safety margin d_safe and the inspection points as a 3D
//! scene (`foxglove.SceneUpdate` and a `foxglove.FrameTransform` tree, in
//! the task's frame), downsampled to `observe::scene::SCENE_HZ`; the
//! `arm/state` mirror, the planner's tracking and the derived channels
//! (latency and lead margin, QP activity, margins, joint velocity against
//! its limit) at the full rate. Each of those channels, and the drawing,
//! is the `observe` crate's, the recorder's too: a live session shows what
//! `run.mcap` holds, on the same topics with the same schemas. Only the
//! viewer's own counts (`/live/stats`) are live alone.
//!
//! It is an observer, scheduled like the recorder (`Scheduling::Observer`:
//! the normal scheduler beside SCHED_FIFO stages, else SCHED_IDLE),
//! its server on one worker thread that inherits that, subscribers only
//! (no listener, so no publisher's notify ever wakes it), polled on a 5 ms
//! timer. It must never publish on the stack's topics, run inside a stage
//! of the stack, or hold a sample longer than one drain. A slow client
//! loses its oldest messages (the SDK's per-client backlog), never the stack.

pub mod channels;
mod clock;
pub mod node;
mod server;

pub use node::{run, Args, Report};
