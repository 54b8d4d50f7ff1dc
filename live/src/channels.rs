//! Every channel the live server advertises, on its own SDK context (so
//! nothing else in the process can log to its clients). Each is one of
//! `observe::channels::Channel::LIVE`, built with that channel's topic and
//! schema: the channels the recording also holds advertise exactly what
//! the file holds.

use std::sync::Arc;

use foxglove::messages::{FrameTransform, SceneUpdate};
use foxglove::{Context, Encode};
use observe::channels::{
    Channel, DeclaredChannel, JointVelocityJson, LatencyJson, MarginsJson, QpJson, StateJson,
    TrackingJson, ViewerStatsJson,
};

/// The server's channels.
pub struct Channels {
    pub world: foxglove::Channel<SceneUpdate>,
    pub arm: foxglove::Channel<SceneUpdate>,
    pub tf: foxglove::Channel<FrameTransform>,
    pub state: foxglove::Channel<StateJson>,
    pub tracking: foxglove::Channel<TrackingJson>,
    pub latency: foxglove::Channel<LatencyJson>,
    pub qp: foxglove::Channel<QpJson>,
    pub margins: foxglove::Channel<MarginsJson>,
    pub joint_velocity: foxglove::Channel<JointVelocityJson>,
    pub stats: foxglove::Channel<ViewerStatsJson>,
}

/// `channel` on `ctx`, with its topic and schema.
fn build<T: Encode>(ctx: &Arc<Context>, channel: Channel) -> foxglove::Channel<T> {
    ctx.channel_builder(channel.topic())
        .schema(channel.foxglove_schema())
        .build()
}

impl Channels {
    /// Advertises every channel of [`Channel::LIVE`] on `ctx`.
    pub fn new(ctx: &Arc<Context>) -> Self {
        Channels {
            world: build(ctx, Channel::SceneWorld),
            arm: build(ctx, Channel::SceneArm),
            tf: build(ctx, Channel::Tf),
            state: build(ctx, Channel::State),
            tracking: build(ctx, Channel::Tracking),
            latency: build(ctx, Channel::Latency),
            qp: build(ctx, Channel::Qp),
            margins: build(ctx, Channel::Margins),
            joint_velocity: build(ctx, Channel::JointVelocity),
            stats: build(ctx, Channel::ViewerStats),
        }
    }
}

/// What a server of the viewer advertises: its channels built on a context
/// of their own, read back from it, as a client sees them.
pub fn advertised() -> Vec<DeclaredChannel> {
    let ctx = Context::new();
    let _channels = Channels::new(&ctx);
    Channel::LIVE
        .iter()
        .filter_map(|c| ctx.get_channel_by_topic(c.topic()))
        .map(|raw| {
            let schema = raw.schema();
            DeclaredChannel {
                topic: raw.topic().to_string(),
                message_encoding: raw.message_encoding().to_string(),
                schema_name: schema.map_or_else(String::new, |s| s.name.clone()),
                schema_encoding: schema.map_or_else(String::new, |s| s.encoding.clone()),
                schema: schema.map_or_else(Vec::new, |s| s.data.to_vec()),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every live channel is advertised once, protobuf, under its schema.
    #[test]
    fn every_live_channel_is_advertised_with_its_schema() {
        let ads = advertised();
        assert_eq!(ads.len(), Channel::LIVE.len());
        for (a, c) in ads.iter().zip(Channel::LIVE) {
            assert_eq!(a.topic, c.topic());
            assert_eq!(a.message_encoding, "protobuf");
            assert_eq!(a.schema_name, c.schema_name());
            assert_eq!(a.schema, c.schema());
        }
    }
}
