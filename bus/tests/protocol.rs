//! `docs/protocol.md` against the code: every message's type name, size,
//! alignment and fields (name, type, offset, size), every topic's service
//! name and QoS, and every flag bit. A change to either side that the other
//! does not follow fails here, with the table the code implies.

use std::collections::BTreeMap;

use bus::messages::layout::{self, Layout};
use bus::messages::{flags, phase, state_flags, PROTOCOL_VERSION};
use bus::topics;

const DOC: &str = include_str!("../../docs/protocol.md");

/// The rows of the markdown table that follows the first line starting with `heading`.
fn table_after<'a>(heading: &str) -> Vec<Vec<&'a str>> {
    let start = DOC
        .lines()
        .position(|l| l.starts_with(heading))
        .unwrap_or_else(|| panic!("docs/protocol.md has no line starting {heading:?}"));
    DOC.lines()
        .skip(start + 1)
        .skip_while(|l| !l.starts_with('|'))
        .take_while(|l| l.starts_with('|'))
        .skip(2)
        .map(|l| {
            l.trim_matches('|')
                .split('|')
                .map(|c| c.trim().trim_matches('`'))
                .collect()
        })
        .collect()
}

fn the_line<'a>(prefix: &str) -> &'a str {
    DOC.lines()
        .find(|l| l.starts_with(prefix))
        .unwrap_or_else(|| panic!("docs/protocol.md has no line starting {prefix:?}"))
}

#[test]
fn the_document_carries_the_protocol_version() {
    assert_eq!(
        the_line("Protocol version:"),
        format!("Protocol version: {PROTOCOL_VERSION}"),
    );
}

#[test]
fn every_message_is_documented_field_by_field() {
    let fields_sum_to_size = |l: &Layout| l.fields.iter().map(|f| f.size).sum::<usize>() == l.size;
    for l in layout::all() {
        // A field added to the struct but not here changes the size.
        assert!(
            fields_sum_to_size(&l),
            "{}: the fields listed do not fill it",
            l.name
        );
        let want = format!(
            "### `{}`: type name `{}`, {} bytes, alignment {}",
            l.name, l.type_name, l.size, l.align
        );
        let heading = format!("### `{}`", l.name);
        assert_eq!(the_line(&heading), want, "heading of {}", l.name);
        let rows = table_after(&heading);
        let expected: Vec<String> = l
            .fields
            .iter()
            .map(|f| format!("| `{}` | `{}` | {} | {} |", f.name, f.ty, f.offset, f.size))
            .collect();
        let got: Vec<String> = rows
            .iter()
            .map(|r| format!("| `{}` | `{}` | {} | {} |", r[0], r[1], r[2], r[3]))
            .collect();
        assert_eq!(
            got,
            expected,
            "{}: the table should be\n| field | type | offset | size | meaning |\n| --- | --- | ---: | ---: | --- |\n{}",
            l.name,
            expected.join("\n")
        );
    }
}

#[test]
fn every_topic_is_documented_with_its_qos() {
    let rows = table_after("## Services");
    let doc: BTreeMap<&str, &Vec<&str>> = rows.iter().map(|r| (r[0], r)).collect();
    assert_eq!(doc.len(), topics::ALL.len(), "one row per topic: {rows:?}");
    for t in topics::ALL {
        let r = doc
            .get(topics::service_name("NS", &t).as_str())
            .unwrap_or_else(|| panic!("no row for {}", topics::service_name("NS", &t)));
        let payload = if t == topics::TRACKING {
            "TrackingMsg".to_string()
        } else if t.values_per_link == 0 {
            "SetpointMsg".to_string()
        } else {
            format!("[f64], {} × n", t.values_per_link)
        };
        assert_eq!(r[1], t.publisher_role.name(), "{}", t.path);
        assert_eq!(r[2], payload, "{}", t.path);
        assert_eq!(r[4], "1", "{}: max publishers", t.path);
        assert_eq!(
            r[5],
            t.max_subscribers.to_string(),
            "{}: max subscribers",
            t.path
        );
        assert_eq!(r[6], topics::BUFFER.to_string(), "{}: buffer", t.path);
        assert_eq!(r[7], "0", "{}: history", t.path);
    }
}

#[test]
fn every_flag_bit_is_documented() {
    let rows = table_after("## Flags");
    let doc: BTreeMap<String, u32> = rows
        .iter()
        .map(|r| (format!("{}::{}", r[0], r[1]), r[2].parse().unwrap()))
        .collect();
    let code = [
        ("flags::DONE", flags::DONE),
        ("flags::HAS_SHAPE", flags::HAS_SHAPE),
        ("flags::STALE", flags::STALE),
        ("flags::FALLBACK", flags::FALLBACK),
        ("flags::QP_ACTIVE", flags::QP_ACTIVE),
        ("flags::BRAKE", flags::BRAKE),
        ("flags::REPEAT", flags::REPEAT),
        ("state_flags::BRAKING", state_flags::BRAKING),
        ("state_flags::FLOOR", state_flags::FLOOR),
        ("phase::WARMUP", phase::WARMUP),
        ("phase::RUNNING", phase::RUNNING),
        ("phase::DONE", phase::DONE),
    ];
    let code: BTreeMap<String, u32> = code.iter().map(|(k, v)| (k.to_string(), *v)).collect();
    assert_eq!(doc, code);
}
