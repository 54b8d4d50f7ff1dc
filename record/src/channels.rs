//! What each channel of a recording holds: its topic, its schema, and the
//! form of its messages. Wire messages keep every header field and name
//! their payload's parts (`/planner/tracking` is the planner's own tip error,
//! state by state); derived channels carry one plottable value per field.
//!
//! Each form is declared once, field by field with its description
//! (`json_form!`): one struct that `foxglove::Encode` gives a protobuf schema
//! and encoding (what the recorder writes, and what Foxglove reads, live or
//! from a file), and that serde reads back (from protobuf through
//! [`crate::proto`], or from the JSON of recordings made before protobuf).
//! [`Channel::wire`] says how a wire channel's form covers its bus message,
//! and the tests check it against `bus::messages::layout`, so a field added
//! to a bus message fails them until the recorder records it or says why not.

use foxglove::prost_types::DescriptorProto;
use foxglove::protobuf::ProtobufField;

/// Message and schema encoding of every channel (MCAP's well-known names).
pub const MESSAGE_ENCODING: &str = "protobuf";
pub const SCHEMA_ENCODING: &str = "protobuf";
/// The message encoding of recordings made before protobuf (read, never written).
pub const JSON_ENCODING: &str = "json";

/// The channels of a recording, in the order they are created.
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
}

/// How a wire channel's JSON form covers its bus message: every field of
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
    pub const ALL: [Channel; 9] = [
        Channel::State,
        Channel::Setpoint,
        Channel::Reference,
        Channel::Command,
        Channel::Trace,
        Channel::Tracking,
        Channel::Latency,
        Channel::Qp,
        Channel::Margins,
    ];

    /// MCAP topic: the bus topic's path for wire messages, `/derived/…` otherwise.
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
        }
    }

    /// The message's name in its package (`State`).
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
        }
    }

    /// The schemas' package, `polyarm.v<protocol version>`.
    pub fn package() -> String {
        format!("polyarm.v{}", bus::messages::PROTOCOL_VERSION)
    }

    /// Schema name: the message's full protobuf name (`polyarm.v1.State`).
    pub fn schema_name(self) -> String {
        format!("{}.{}", Self::package(), self.message_name())
    }

    /// The fields of the channel's form, in order.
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
        }
    }

    /// The channel's schema: a FileDescriptorSet that holds the message
    /// [`Channel::schema_name`].
    pub fn schema(self) -> Vec<u8> {
        let mut message = self.descriptor().unwrap_or_default();
        // The derive cannot see an `Option` through `json_form!`'s types:
        // mark the optional fields as protoc would.
        for f in self.fields().iter().filter(|f| f.kind == Kind::OptNum) {
            crate::proto::mark_optional(&mut message, f.name);
        }
        crate::proto::schema_bytes(&Self::package(), self.message_name(), message)
    }

    /// [`Channel::schema`] as the `foxglove` crate takes it, for a live
    /// channel (`foxglove::ChannelBuilder::schema`, message encoding
    /// [`MESSAGE_ENCODING`]) that logs what `foxglove::Encode::encode` makes
    /// of the forms: it then shows what the file shows.
    pub fn foxglove_schema(self) -> foxglove::Schema {
        foxglove::Schema::new(self.schema_name(), SCHEMA_ENCODING, self.schema())
    }

    /// The bus message a wire channel records (`None` for a derived channel).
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
            Channel::Command => ("CommandHeader", &["config_hash", "links"], &["qd_cmd"]),
            Channel::Trace => (
                "TraceHeader",
                &["links", "_reserved", "state_ns"],
                &["q", "qd", "qdd", "qd_applied"],
            ),
            Channel::Tracking => ("TrackingMsg", &["state_ns"], &[]),
            Channel::Latency | Channel::Qp | Channel::Margins => return None,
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
            $($(#[doc = $doc])? pub $f: $t,)*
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

mod forms;
pub use forms::{
    CommandJson, LatencyJson, MarginsJson, QpJson, ReferenceJson, SetpointJson, StampsJson,
    StateJson, TraceJson, TrackingJson, Xy,
};

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use bus::messages::{
        layout, CommandHeader, ReferenceHeader, SetpointMsg, StateHeader, TraceHeader, TrackingMsg,
    };
    use serde::Serialize;
    use serde_json::Value;

    use super::*;
    use crate::derive::Deriver;

    /// Whether a bus field of type `ty` may be recorded as `kind`.
    fn records_as(ty: &str, kind: Kind) -> bool {
        matches!(
            (ty, kind),
            ("u32" | "u64" | "i64", Kind::Int)
                | ("u32", Kind::Bool)
                | ("f64", Kind::Num | Kind::OptNum)
                | ("[f64; 2]", Kind::Xy)
                | ("[f64; 3]", Kind::Array)
                | ("Stamps", Kind::Stamps)
        )
    }

    fn names(fields: &[Field]) -> BTreeSet<&'static str> {
        fields.iter().map(|f| f.name).collect()
    }

    /// Every field of a wire channel's bus message is recorded under its own
    /// name with a matching kind, or listed as left out; the rest is payload.
    #[test]
    fn each_wire_channel_covers_its_bus_message() {
        for c in Channel::ALL {
            let Some(w) = c.wire() else { continue };
            let l = layout::of(w.message).unwrap_or_else(|| panic!("no bus message {}", w.message));
            let fields = c.fields();
            let mut want = BTreeSet::new();
            for bf in &l.fields {
                if w.left_out.contains(&bf.name) {
                    continue;
                }
                let f = fields
                    .iter()
                    .find(|f| f.name == bf.name)
                    .unwrap_or_else(|| {
                        panic!(
                            "{}: {}.{} is neither recorded nor left out",
                            c.topic(),
                            w.message,
                            bf.name
                        )
                    });
                assert!(
                    records_as(&bf.ty, f.kind),
                    "{}: {} ({}) recorded as {:?}",
                    c.topic(),
                    bf.name,
                    bf.ty,
                    f.kind
                );
                want.insert(bf.name);
            }
            for name in w.left_out {
                assert!(
                    l.field(name).is_some(),
                    "{}: no field {name} to leave out",
                    c.topic()
                );
            }
            for name in w.payload {
                assert!(
                    l.field(name).is_none(),
                    "{}: payload {name} is a header field",
                    c.topic()
                );
                want.insert(name);
            }
            assert_eq!(names(fields), want, "{}", c.topic());
        }
    }

    #[test]
    fn the_stamps_are_recorded_field_by_field() {
        let l = layout::of("Stamps").unwrap();
        let bus: Vec<&str> = l.fields.iter().map(|f| f.name).collect();
        let json: Vec<&str> = StampsJson::FIELDS.iter().map(|f| f.name).collect();
        assert_eq!(json, bus);
        assert!(StampsJson::FIELDS.iter().all(|f| f.kind == Kind::Int));
        assert_eq!(names(Xy::FIELDS), BTreeSet::from(["x", "y"]));
    }

    /// `m` encoded as its channel's protobuf and decoded with the schema.
    fn round_trip<T: foxglove::Encode>(c: Channel, m: &T) -> Value {
        let mut bytes = Vec::new();
        m.encode(&mut bytes).unwrap();
        crate::proto::Decoder::new(&c.schema(), &c.schema_name())
            .unwrap()
            .to_value(&bytes)
            .unwrap()
    }

    fn check<T: foxglove::Encode + Serialize>(c: Channel, m: &T) {
        let want = serde_json::to_value(m).unwrap();
        let got = round_trip(c, m);
        assert_eq!(got, want, "{}", c.topic());
        let keys: BTreeSet<&str> = got
            .as_object()
            .unwrap()
            .keys()
            .map(String::as_str)
            .collect();
        assert_eq!(keys, names(c.fields()), "{}", c.topic());
    }

    /// Every message decodes from its protobuf, with the schema the file
    /// holds, to exactly what serde makes of it: each field of the form,
    /// under its name, with its value (`null` for a non-finite or absent one).
    #[test]
    fn each_message_round_trips_through_its_schema() {
        let state = StateHeader {
            links: 2,
            cycle: 7,
            run_cycle: -1,
            ..Default::default()
        };
        let mut command = CommandHeader {
            links: 1,
            run_cycle: 3,
            ..Default::default()
        };
        command.stamps.state_ns = 1_000;
        command.stamps.safety_ns = 9_000;
        let trace = TraceHeader {
            links: 1,
            clearance_m: f64::NAN,
            self_clearance_m: 0.25,
            tip: [0.5, -0.25],
            ..Default::default()
        };
        let setpoint = SetpointMsg {
            line: [1.0, -2.0, 3.5],
            position: [0.1, 0.2],
            ..Default::default()
        };
        check(
            Channel::State,
            &StateJson::new(&state, &[0.1, -0.2, 0.3, 0.4]),
        );
        check(Channel::Setpoint, &SetpointJson::new(&setpoint));
        check(
            Channel::Reference,
            &ReferenceJson::new(&ReferenceHeader::default(), &[]),
        );
        check(Channel::Command, &CommandJson::new(&command, &[0.5]));
        check(
            Channel::Trace,
            &TraceJson::new(&trace, &[0.1, 0.2, 0.3, 0.4]),
        );
        check(
            Channel::Tracking,
            &TrackingJson::new(&TrackingMsg {
                undisturbed: 1,
                ..Default::default()
            }),
        );
        check(Channel::Latency, &Deriver::latency(&command));
        check(Channel::Qp, &Deriver::qp(&command));
        let deriver = Deriver::new(vec![-1.0], vec![1.0]);
        check(
            Channel::Margins,
            &deriver.margins(&trace, &[0.1, 0.2, 0.3, 0.4]),
        );
    }

    /// Each schema names its message and its nested types absolutely, in
    /// the package of the protocol version.
    #[test]
    fn each_schema_is_one_message_of_the_package() {
        use prost::Message;
        for c in Channel::ALL {
            let set = foxglove::prost_types::FileDescriptorSet::decode(&c.schema()[..]).unwrap();
            assert_eq!(set.file.len(), 1);
            let file = &set.file[0];
            assert_eq!(file.package(), Channel::package());
            assert_eq!(file.message_type.len(), 1);
            let m = &file.message_type[0];
            assert_eq!(m.name(), c.message_name());
            let live = c.foxglove_schema();
            assert_eq!(
                (live.name.as_str(), live.encoding.as_str()),
                (c.schema_name().as_str(), "protobuf")
            );
            assert_eq!(live.data.as_ref(), c.schema().as_slice());
            for f in m.field.iter().filter(|f| f.type_name.is_some()) {
                assert!(
                    f.type_name().starts_with(&format!(".{}.", c.schema_name())),
                    "{f:?}"
                );
            }
            let names: Vec<&str> = m.field.iter().map(|f| f.name()).collect();
            let forms: Vec<&str> = c.fields().iter().map(|f| f.name).collect();
            assert_eq!(names, forms, "{}", c.topic());
            for (f, form) in m.field.iter().zip(c.fields()) {
                assert_eq!(f.proto3_optional(), form.kind == Kind::OptNum, "{f:?}");
            }
        }
    }
}
