//! The channels against the bus's messages and their schemas (a test
//! module: `channels` declares it under `#[cfg(test)]`).

#[cfg(test)]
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
            | ("[u64; 16]", Kind::Indices)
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
    command.binding_rows = 1;
    command.binding_links[0] = 1;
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
    let deriver = Deriver::new(crate::derive::Limits {
        qmin: vec![-1.0],
        qmax: vec![1.0],
        vmax: vec![2.0],
        d_safe_m: 0.05,
    });
    check(
        Channel::Margins,
        &deriver.margins(&trace, &[0.1, 0.2, 0.3, 0.4]),
    );
    check(
        Channel::JointVelocity,
        &deriver.joint_velocity(&state, &[0.1, -0.2, 0.3, 0.4]),
    );
    check(
        Channel::ViewerStats,
        &ViewerStatsJson {
            states: 3,
            ..Default::default()
        },
    );
}

/// The scene's channels carry Foxglove's own schemas, as the SDK gives them.
#[test]
fn the_scene_channels_have_foxglove_schemas() {
    use foxglove::Encode;
    let scene = foxglove::messages::SceneUpdate::get_schema().unwrap();
    let tf = foxglove::messages::FrameTransform::get_schema().unwrap();
    for (c, want) in [
        (Channel::SceneWorld, &scene),
        (Channel::SceneArm, &scene),
        (Channel::Tf, &tf),
    ] {
        assert!(c.is_foxglove() && c.fields().is_empty());
        assert_eq!(c.schema_name(), want.name);
        assert_eq!(c.schema(), want.data.as_ref());
        assert_eq!(c.foxglove_schema(), *want);
    }
    assert_eq!(Channel::SceneArm.schema_name(), "foxglove.SceneUpdate");
    assert_eq!(Channel::Tf.schema_name(), "foxglove.FrameTransform");
}

/// The file holds every channel but the viewer's counts; the live view
/// every channel of the file but the wire mirrors it only draws and plots from.
#[test]
fn the_file_and_the_live_view_share_all_but_a_few() {
    let file: BTreeSet<Channel> = Channel::FILE.iter().copied().collect();
    let live: BTreeSet<Channel> = Channel::LIVE.into_iter().collect();
    let all: BTreeSet<Channel> = Channel::ALL.into_iter().collect();
    assert_eq!(file.union(&live).copied().collect::<BTreeSet<_>>(), all);
    let live_only: Vec<Channel> = live.difference(&file).copied().collect();
    assert_eq!(live_only, [Channel::ViewerStats]);
    let file_only: Vec<Channel> = file.difference(&live).copied().collect();
    assert_eq!(
        file_only,
        [
            Channel::Setpoint,
            Channel::Reference,
            Channel::Command,
            Channel::Trace
        ]
    );
    let topics: BTreeSet<&str> = Channel::ALL.iter().map(|c| c.topic()).collect();
    assert_eq!(topics.len(), Channel::ALL.len());
}

/// Each schema names its message and its nested types absolutely, in
/// the package of the protocol version.
#[test]
fn each_schema_is_one_message_of_the_package() {
    use prost::Message;
    for c in Channel::ALL.into_iter().filter(|c| !c.is_foxglove()) {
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

/// The command's binding links go into the file as the indices of the
/// mask's bits, across its words, up to the command's link count.
#[test]
fn binding_links_are_recorded_as_indices() {
    let mut h = CommandHeader {
        links: 70,
        binding_rows: 2,
        ..Default::default()
    };
    h.binding_links[0] = 1 << 3;
    h.binding_links[1] = (1 << 1) | (1 << 20);
    let c = CommandJson::new(&h, &[0.0; 70]);
    // Bit 20 of word 1 is link 84, past the command's 70 links.
    assert_eq!(c.binding_links, [3, 65]);
    assert_eq!(c.binding_rows, 2);
    assert!(h.binds(65) && !h.binds(64) && !h.binds(5000));
}
