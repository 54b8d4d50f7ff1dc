//! Every channel of the observers, defined once: its topic, its schema
//! (name and bytes), the form of its messages, and which of the two
//! observers carries it ([`Channel::FILE`]: the recorder's `run.mcap`;
//! [`Channel::LIVE`]: the live viewer). A channel both carry is the same
//! channel in both, so a file and a live session look the same.
//!
//! Wire messages keep every header field and name their payload's parts
//! (`/planner/tracking` is the planner's own tip error, state by state);
//! derived channels carry one plottable value per field; the 3D scene is
//! Foxglove's own `foxglove.SceneUpdate` and `foxglove.FrameTransform`.
//!
//! Each form is declared once, field by field with its description
//! (`json_form!`): one struct that `foxglove::Encode` gives a protobuf schema
//! and encoding (what the recorder writes and the viewer sends), and that
//! serde reads back (from protobuf through [`crate::proto`], or from the
//! JSON of recordings made before protobuf). [`Channel::wire`] says how a
//! wire channel's form covers its bus message, and the tests check it
//! against `bus::messages::layout`, so a field added to a bus message fails
//! them until the recorder records it or says why not.

use foxglove::prost_types::DescriptorProto;
use foxglove::protobuf::ProtobufField;
use foxglove::Encode;

/// Message and schema encoding of every channel (MCAP's well-known names).
pub const MESSAGE_ENCODING: &str = "protobuf";
pub const SCHEMA_ENCODING: &str = "protobuf";
/// The message encoding of recordings made before protobuf (read, never written).
pub const JSON_ENCODING: &str = "json";

/// A channel as it declares itself to a reader: in a file's channel record
/// or in a live server's advertisement (the tests hold the two side by side).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeclaredChannel {
    pub topic: String,
    pub message_encoding: String,
    /// The schema's name, encoding and bytes (empty without a schema).
    pub schema_name: String,
    pub schema_encoding: String,
    pub schema: Vec<u8>,
}

/// The observers' channels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    State,
    Setpoint,
    Reference,
    Command,
    Trace,
    Tracking,
    Latency,
    Qp,
    Margins,
    JointVelocity,
    /// The task's world: obstacles, the d_safe band, inspection points.
    SceneWorld,
    /// The arm: links, joints, tip and planned tip.
    SceneArm,
    /// The frames: `world` → `task`, `task` → `tip`, `task` → `target`.
    Tf,
    /// The live viewer's own counts (nothing of the stack: not recorded).
    ViewerStats,
}

/// How a wire channel's form covers its bus message: every field of
/// `message` is in the form under its own name except those `left_out`, and
/// the form adds `payload`, the message's joint data by part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wire {
    /// The bus message's struct (`StateHeader`).
    pub message: &'static str,
    pub left_out: &'static [&'static str],
    pub payload: &'static [&'static str],
}

impl Channel {
    pub const ALL: [Channel; 14] = [
        Channel::State,
        Channel::Setpoint,
        Channel::Reference,
        Channel::Command,
        Channel::Trace,
        Channel::Tracking,
        Channel::Latency,
        Channel::Qp,
        Channel::Margins,
        Channel::JointVelocity,
        Channel::SceneWorld,
        Channel::SceneArm,
        Channel::Tf,
        Channel::ViewerStats,
    ];

    /// The channels of a recording, in the order they are created: all but
    /// the viewer's own counts (the last of [`Channel::ALL`]).
    pub const FILE: &'static [Channel] = Channel::ALL.split_at(Channel::ALL.len() - 1).0;

    /// The channels of the live view: the scene, the state and what is
    /// plotted, and the viewer's counts. The setpoints, references, commands
    /// and traces themselves are in the file only (the viewer sends what is
    /// drawn and plotted from them).
    pub const LIVE: [Channel; 10] = [
        Channel::SceneWorld,
        Channel::SceneArm,
        Channel::Tf,
        Channel::State,
        Channel::Tracking,
        Channel::Latency,
        Channel::Qp,
        Channel::Margins,
        Channel::JointVelocity,
        Channel::ViewerStats,
    ];

    /// MCAP and live topic: the bus topic's path for wire messages,
    /// `/derived/…` for what is computed from them, `/scene/…` and `/tf`
    /// for the 3D scene.
    pub fn topic(self) -> &'static str {
        match self {
            Channel::State => "/arm/state",
            Channel::Setpoint => "/planner/setpoint",
            Channel::Reference => "/ik/reference",
            Channel::Command => "/safety/command",
            Channel::Trace => "/arm/trace",
            Channel::Tracking => "/planner/tracking",
            Channel::Latency => "/derived/latency",
            Channel::Qp => "/derived/qp",
            Channel::Margins => "/derived/margins",
            Channel::JointVelocity => "/derived/joint_velocity",
            Channel::SceneWorld => "/scene/world",
            Channel::SceneArm => "/scene/arm",
            Channel::Tf => "/tf",
            Channel::ViewerStats => "/live/stats",
        }
    }

    /// The message's name in its package (`State`, `SceneUpdate`).
    pub fn message_name(self) -> &'static str {
        match self {
            Channel::State => "State",
            Channel::Setpoint => "Setpoint",
            Channel::Reference => "Reference",
            Channel::Command => "Command",
            Channel::Trace => "Trace",
            Channel::Tracking => "Tracking",
            Channel::Latency => "Latency",
            Channel::Qp => "Qp",
            Channel::Margins => "Margins",
            Channel::JointVelocity => "JointVelocity",
            Channel::SceneWorld | Channel::SceneArm => "SceneUpdate",
            Channel::Tf => "FrameTransform",
            Channel::ViewerStats => "ViewerStats",
        }
    }

    /// Whether the schema is Foxglove's own (`foxglove.SceneUpdate`), not a
    /// form of ours.
    pub fn is_foxglove(self) -> bool {
        matches!(self, Channel::SceneWorld | Channel::SceneArm | Channel::Tf)
    }

    /// The schemas' package, `polyarm.v<protocol version>`.
    pub fn package() -> String {
        format!("polyarm.v{}", bus::messages::PROTOCOL_VERSION)
    }

    /// Schema name: the message's full protobuf name (`polyarm.v1.State`,
    /// `foxglove.SceneUpdate`).
    pub fn schema_name(self) -> String {
        match self.foxglove_schema_of() {
            Some(s) => s.name,
            None => format!("{}.{}", Self::package(), self.message_name()),
        }
    }

    /// Foxglove's schema of a scene channel.
    fn foxglove_schema_of(self) -> Option<foxglove::Schema> {
        match self {
            Channel::SceneWorld | Channel::SceneArm => {
                foxglove::messages::SceneUpdate::get_schema()
            }
            Channel::Tf => foxglove::messages::FrameTransform::get_schema(),
            _ => None,
        }
    }

    /// The fields of the channel's form, in order (none for Foxglove's).
    pub(crate) fn fields(self) -> &'static [Field] {
        match self {
            Channel::State => StateJson::FIELDS,
            Channel::Setpoint => SetpointJson::FIELDS,
            Channel::Reference => ReferenceJson::FIELDS,
            Channel::Command => CommandJson::FIELDS,
            Channel::Trace => TraceJson::FIELDS,
            Channel::Tracking => TrackingJson::FIELDS,
            Channel::Latency => LatencyJson::FIELDS,
            Channel::Qp => QpJson::FIELDS,
            Channel::Margins => MarginsJson::FIELDS,
            Channel::JointVelocity => JointVelocityJson::FIELDS,
            Channel::ViewerStats => ViewerStatsJson::FIELDS,
            Channel::SceneWorld | Channel::SceneArm | Channel::Tf => &[],
        }
    }

    /// The protobuf descriptor `foxglove::Encode` derives for the form.
    fn descriptor(self) -> Option<DescriptorProto> {
        match self {
            Channel::State => StateJson::message_descriptor(),
            Channel::Setpoint => SetpointJson::message_descriptor(),
            Channel::Reference => ReferenceJson::message_descriptor(),
            Channel::Command => CommandJson::message_descriptor(),
            Channel::Trace => TraceJson::message_descriptor(),
            Channel::Tracking => TrackingJson::message_descriptor(),
            Channel::Latency => LatencyJson::message_descriptor(),
            Channel::Qp => QpJson::message_descriptor(),
            Channel::Margins => MarginsJson::message_descriptor(),
            Channel::JointVelocity => JointVelocityJson::message_descriptor(),
            Channel::ViewerStats => ViewerStatsJson::message_descriptor(),
            Channel::SceneWorld | Channel::SceneArm | Channel::Tf => None,
        }
    }

    /// The channel's schema: a FileDescriptorSet that holds the message
    /// [`Channel::schema_name`] (Foxglove's own for the scene).
    pub fn schema(self) -> Vec<u8> {
        if let Some(s) = self.foxglove_schema_of() {
            return s.data.into_owned();
        }
        let mut message = self.descriptor().unwrap_or_default();
        // The derive cannot see an `Option` through `json_form!`'s types:
        // mark the optional fields as protoc would.
        for f in self.fields().iter().filter(|f| f.kind == Kind::OptNum) {
            crate::proto::mark_optional(&mut message, f.name);
        }
        crate::proto::schema_bytes(&Self::package(), self.message_name(), message)
    }

    /// [`Channel::schema`] as the `foxglove` crate takes it: the live
    /// viewer's channels are built with it (`foxglove::ChannelBuilder::schema`),
    /// so they advertise what the file holds.
    pub fn foxglove_schema(self) -> foxglove::Schema {
        foxglove::Schema::new(self.schema_name(), SCHEMA_ENCODING, self.schema())
    }

    /// The bus message a wire channel records (`None` for any other).
    /// Left out: the hashes (they identify the configuration and the task,
    /// which `polyarm run` attaches to the file whole); `links` (the length
    /// of each payload part); `state_ns` (the message's log time); `_reserved`
    /// (padding).
    pub fn wire(self) -> Option<Wire> {
        let (message, left_out, payload): (&str, &[&str], &[&str]) = match self {
            Channel::State => ("StateHeader", &["config_hash", "task_hash"], &["q", "qd"]),
            // `since_cycle` equals `cycle` in a setpoint.
            Channel::Setpoint => ("SetpointMsg", &["since_cycle", "config_hash"], &[]),
            // `since_cycle` is the setpoint's.
            Channel::Reference => (
                "ReferenceHeader",
                &["since_cycle", "config_hash", "links", "_reserved"],
                &["q_ref", "qd_ref", "qdd_ref"],
            ),
            Channel::Command => (
                "CommandHeader",
                &["config_hash", "links", "_reserved"],
                &["qd_cmd"],
            ),
            Channel::Trace => (
                "TraceHeader",
                &["links", "_reserved", "state_ns"],
                &["q", "qd", "qdd", "qd_applied"],
            ),
            Channel::Tracking => ("TrackingMsg", &["state_ns"], &[]),
            _ => return None,
        };
        Some(Wire {
            message,
            left_out,
            payload,
        })
    }
}

/// One field of a form: its name and what it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Field {
    pub name: &'static str,
    pub kind: Kind,
}

/// What a field is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    Int,
    /// A number (`null` in the JSON of old recordings where it was not finite).
    Num,
    /// A number that may be absent (`optional` in the schema).
    OptNum,
    Bool,
    /// An array of numbers.
    Array,
    /// The indices of the set bits of a bus bit mask.
    Indices,
    Xy,
    Stamps,
}

/// The [`Kind`] of each Rust type a form's field has.
trait JsonKind {
    const KIND: Kind;
}

macro_rules! json_kind {
    ($kind:ident: $($t:ty),*) => { $(impl JsonKind for $t { const KIND: Kind = Kind::$kind; })* };
}
json_kind!(Int: u8, u32, u64, i64);
json_kind!(Num: f64);
json_kind!(OptNum: Option<f64>);
json_kind!(Bool: bool);
json_kind!(Array: Vec<f64>);
json_kind!(Indices: Vec<u32>);
json_kind!(Xy: Xy);
json_kind!(Stamps: StampsJson);

impl<const N: usize> JsonKind for [f64; N] {
    const KIND: Kind = Kind::Array;
}

/// `json_form! { #[…] pub struct Name { field: Type = "description", … } }`
/// (the description is optional): the struct, encoded in field order (the
/// protobuf field numbers are the positions, from 1) with each description
/// as the field's doc, and `Name::FIELDS`, from one list. Adding a field
/// anywhere but at the end renumbers the ones after it: the reader follows
/// the schema in each file, so old files still read.
macro_rules! json_form {
    (
        $(#[$m:meta])*
        pub struct $name:ident { $($f:ident: $t:ty $(= $doc:literal)?),* $(,)? }
    ) => {
        $(#[$m])*
        #[derive(::serde::Serialize, ::serde::Deserialize, ::foxglove::Encode)]
        pub struct $name {
            // A field the file's schema lacks (a file written before the
            // field was added) reads as its default; a float the file holds
            // as null (protobuf's NaN has no JSON form) as NaN.
            $($(#[doc = $doc])?
            #[serde(default, deserialize_with = "crate::channels::null_as")]
            pub $f: $t,)*
        }

        impl $name {
            /// The fields, in order. (Only the tests read those of the
            /// nested forms, `Xy` and `StampsJson`.)
            #[cfg_attr(not(test), allow(dead_code))]
            pub(crate) const FIELDS: &'static [$crate::channels::Field] = &[$($crate::channels::Field {
                name: stringify!($f),
                kind: <$t as $crate::channels::JsonKind>::KIND,
            }),*];
        }
    };
}

/// What a field of a form reads as where the decoded message holds null:
/// NaN for a float (a non-finite double decodes to null), else its default.
pub trait NullAs: Sized {
    fn null() -> Self;
}

impl NullAs for f64 {
    fn null() -> Self {
        f64::NAN
    }
}

impl<T> NullAs for Option<T> {
    fn null() -> Self {
        None
    }
}

macro_rules! null_as_default {
    ($($t:ty),*) => {
        $(impl NullAs for $t {
            fn null() -> Self {
                Self::default()
            }
        })*
    };
}
null_as_default!(
    u64,
    i64,
    u32,
    u8,
    bool,
    Vec<f64>,
    Vec<u32>,
    [f64; 3],
    forms::Xy,
    forms::StampsJson
);

/// Deserializes a form's field, null as [`NullAs::null`].
///
/// # Errors
/// The deserializer's, for a value of another type.
pub fn null_as<'de, D, T>(d: D) -> Result<T, D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de> + NullAs,
{
    Ok(<Option<T> as serde::Deserialize>::deserialize(d)?.unwrap_or_else(T::null))
}

mod forms;
pub use forms::{
    CommandJson, JointVelocityJson, LatencyJson, MarginsJson, QpJson, ReferenceJson, SetpointJson,
    StampsJson, StateJson, TraceJson, TrackingJson, ViewerStatsJson, Xy,
};

#[cfg(test)]
mod tests;
