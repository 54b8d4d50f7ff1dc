//! Every channel the live server advertises, on its own SDK context (so
//! nothing else in the process can log to its clients). Topic, schema and
//! rate: the 3D scene at [`crate::node::SCENE_HZ`], the world once a second
//! (a client that joins late still gets it), the rest at the full rate.

use std::sync::Arc;

use foxglove::messages::{FrameTransform, SceneUpdate};
use foxglove::{Channel, Context};

use crate::plots::{ArmState, JointVelocity, Latency, Margins, Tracking, ViewerStats};

/// The topics, as a client (and the layout in `tools/foxglove/`) names them.
pub mod topic {
    /// `foxglove.SceneUpdate`: obstacles, d_safe band, inspection points; 1 Hz.
    pub const WORLD: &str = "/scene/world";
    /// `foxglove.SceneUpdate`: links, joints, tip and planned tip; downsampled.
    pub const ARM: &str = "/scene/arm";
    /// `foxglove.FrameTransform`: world → task, task → tip, task → target.
    pub const TF: &str = "/tf";
    /// `polyarm.ArmState`: every `arm/state` message.
    pub const STATE: &str = "/arm/state";
    pub const TRACKING: &str = "/plot/tracking";
    pub const MARGINS: &str = "/plot/margins";
    pub const JOINT_VELOCITY: &str = "/plot/joint_velocity";
    pub const LATENCY: &str = "/plot/latency";
    pub const STATS: &str = "/live/stats";
}

/// The server's channels.
pub struct Channels {
    pub world: Channel<SceneUpdate>,
    pub arm: Channel<SceneUpdate>,
    pub tf: Channel<FrameTransform>,
    pub state: Channel<ArmState>,
    pub tracking: Channel<Tracking>,
    pub margins: Channel<Margins>,
    pub joint_velocity: Channel<JointVelocity>,
    pub latency: Channel<Latency>,
    pub stats: Channel<ViewerStats>,
}

impl Channels {
    /// Advertises every channel on `ctx`.
    pub fn new(ctx: &Arc<Context>) -> Self {
        Channels {
            world: ctx.channel_builder(topic::WORLD).build(),
            arm: ctx.channel_builder(topic::ARM).build(),
            tf: ctx.channel_builder(topic::TF).build(),
            state: ctx.channel_builder(topic::STATE).build(),
            tracking: ctx.channel_builder(topic::TRACKING).build(),
            margins: ctx.channel_builder(topic::MARGINS).build(),
            joint_velocity: ctx.channel_builder(topic::JOINT_VELOCITY).build(),
            latency: ctx.channel_builder(topic::LATENCY).build(),
            stats: ctx.channel_builder(topic::STATS).build(),
        }
    }
}
