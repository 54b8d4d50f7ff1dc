//! A file and a live session look the same: the channels the live viewer
//! advertises against those the recorder writes into `run.mcap` (an empty
//! recording, read back), and the layout in `tools/foxglove` against both.
//! Each topic both carry has the same schema name, the same encodings and
//! the same schema bytes; the names are the ones written out below, so a
//! change to either side fails here.

mod common;

use std::collections::{BTreeMap, BTreeSet};

use common::channels::{FILE_ONLY, LIVE_ONLY, SCHEMAS};

/// (message encoding, schema name, schema encoding, schema bytes) per topic.
type Channels = BTreeMap<String, (String, String, String, Vec<u8>)>;

/// The channels of an empty recording, written into a folder of `tag`'s own.
fn recorded(tag: &str) -> Channels {
    let dir = std::env::temp_dir().join(format!("polyarm-schemas-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("empty.mcap");
    record::McapSink::create(&path, 1 << 20)
        .unwrap()
        .finish()
        .unwrap();
    let rec = record::Recording::open(&path).unwrap();
    let out = rec
        .channels()
        .unwrap()
        .into_iter()
        .map(|c| {
            let v = (
                c.message_encoding,
                c.schema_name,
                c.schema_encoding,
                c.schema,
            );
            (c.topic, v)
        })
        .collect();
    let _ = std::fs::remove_dir_all(dir);
    out
}

fn advertised() -> Channels {
    live::channels::advertised()
        .into_iter()
        .map(|a| {
            let v = (
                a.message_encoding,
                a.schema_name,
                a.schema_encoding,
                a.schema,
            );
            (a.topic, v)
        })
        .collect()
}

#[test]
fn the_viewer_advertises_what_the_file_holds() {
    let (file, live) = (recorded("same"), advertised());
    let want: BTreeMap<&str, &str> = SCHEMAS.into_iter().collect();
    for (side, channels) in [("file", &file), ("live", &live)] {
        for (topic, (encoding, name, schema_encoding, bytes)) in channels {
            assert_eq!(
                want.get(topic.as_str()).copied(),
                Some(name.as_str()),
                "{side}: {topic}"
            );
            assert_eq!(
                (encoding.as_str(), schema_encoding.as_str()),
                ("protobuf", "protobuf")
            );
            assert!(!bytes.is_empty(), "{side}: {topic} has no schema");
        }
    }
    let shared: Vec<&String> = live.keys().filter(|t| file.contains_key(*t)).collect();
    assert_eq!(
        shared.len(),
        SCHEMAS.len() - FILE_ONLY.len() - LIVE_ONLY.len()
    );
    for topic in shared {
        assert_eq!(
            file[topic], live[topic],
            "{topic}: the file and the live view differ"
        );
    }
    let file_only: Vec<&str> = file
        .keys()
        .filter(|t| !live.contains_key(*t))
        .map(String::as_str)
        .collect();
    let live_only: Vec<&str> = live
        .keys()
        .filter(|t| !file.contains_key(*t))
        .map(String::as_str)
        .collect();
    assert_eq!(file_only, FILE_ONLY);
    assert_eq!(live_only, LIVE_ONLY);
}

/// The topics a layout's panels name: the 3D panel's topics, each plot
/// path's topic (up to its first `.`), a raw-message panel's topic path.
fn layout_topics(v: &serde_json::Value, out: &mut BTreeSet<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, v) in m {
                if k.starts_with('/') {
                    out.insert(k.clone());
                }
                if matches!(k.as_str(), "value" | "topicPath") {
                    if let Some(path) = v.as_str().filter(|p| p.starts_with('/')) {
                        out.insert(path.split('.').next().unwrap_or(path).to_string());
                    }
                }
                layout_topics(v, out);
            }
        }
        serde_json::Value::Array(a) => a.iter().for_each(|v| layout_topics(v, out)),
        _ => {}
    }
}

/// The layout names only channels that both a file and a live session have,
/// but for the viewer's own counts (docs/live.md says so).
#[test]
fn the_layout_names_channels_of_both() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tools/foxglove/polyarm-live.json"
    ))
    .unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut topics = BTreeSet::new();
    layout_topics(&layout, &mut topics);
    let (file, live) = (recorded("layout"), advertised());
    // Every channel the layout's panels plot or draw.
    let want: BTreeSet<String> = [
        "/derived/joint_velocity",
        "/derived/latency",
        "/derived/margins",
        "/live/stats",
        "/planner/tracking",
        "/scene/arm",
        "/scene/world",
    ]
    .map(String::from)
    .into();
    assert_eq!(topics, want);
    for t in &topics {
        let both = file.contains_key(t) && live.contains_key(t);
        assert!(
            both || LIVE_ONLY.contains(&t.as_str()),
            "the layout names {t}"
        );
    }
}
