//! The stack configuration: defaults, files, overrides and their errors.

use config::{PerJoint, StackConfig};

#[test]
fn defaults_round_trip_and_validate() {
    let d = StackConfig::default();
    d.validate().unwrap();
    let back = StackConfig::from_toml(&d.to_toml()).unwrap();
    assert_eq!(back, d);
    assert_eq!(d.velocity_limits().len(), 6);
}

#[test]
fn overrides_apply_in_order_and_reach_nested_keys() {
    let c = StackConfig::load(
        None,
        &[
            "links=4".into(),
            "limits.joint_velocity=[1.0, 2.0, 3.0, 4.0]".into(),
            "ik.solver=pinv".into(),
            "namespace=\"abc\"".into(),
            "rate_hz=500".into(),
        ],
    )
    .unwrap();
    assert_eq!(c.links, 4);
    assert_eq!(c.velocity_limits(), vec![1.0, 2.0, 3.0, 4.0]);
    assert_eq!(c.ik.solver, config::IkSolver::Pinv);
    assert_eq!(c.namespace, "abc");
    assert_eq!(c.period_s(), 0.002);
    assert_eq!(
        c.limits.joint_velocity,
        PerJoint::Each(vec![1.0, 2.0, 3.0, 4.0])
    );
}

#[test]
fn errors_name_the_key() {
    let cases: &[(&[&str], &str)] = &[
        (&["nope=1"], "nope"),
        (&["limits.nope=1"], "nope"),
        (&["links=1"], "links"),
        (
            &["links=6", "limits.joint_velocity=[1.0]"],
            "limits.joint_velocity",
        ),
        (
            &["limits.joint_acceleration=-1.0"],
            "limits.joint_acceleration",
        ),
        (&["namespace=\"a/b\""], "namespace"),
        (&["rate_hz=nan"], "rate_hz"),
        (&["safety.feedback_gain=2.0"], "safety.feedback_gain"),
        (&["deadline_ms=0"], "deadline_ms"),
        (&["deadline_ms=101"], "at most 100"),
        (&["rate_hz=10000", "lead_ms=7"], "at most 64"),
        (&["deadline_cycles=2.5"], "whole number"),
        (&["deadline_cycles=5", "deadline_ms=5"], "both set"),
        (&["links"], "key=value"),
    ];
    for (sets, needle) in cases {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let err = StackConfig::load(None, &sets).unwrap_err().to_string();
        assert!(err.contains(needle), "{sets:?}: {err}");
        assert!(!err.contains('\n'), "one line: {err}");
    }
}

#[test]
fn file_errors_name_the_file() {
    let dir = std::env::temp_dir().join(format!("polyarm-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "links = 6\n[limits]\nspeed = 1\n").unwrap();
    let err = StackConfig::load(Some(&bad), &[]).unwrap_err().to_string();
    assert!(err.contains("bad.toml") && err.contains("speed"), "{err}");
    let missing = StackConfig::load(Some(&dir.join("missing.toml")), &[])
        .unwrap_err()
        .to_string();
    assert!(missing.contains("missing.toml"), "{missing}");
    let good = dir.join("good.toml");
    std::fs::write(&good, "links = 8\n[safety]\ntip_weight = 3.0\n").unwrap();
    let c = StackConfig::load(Some(&good), &["links=9".into()]).unwrap();
    assert_eq!((c.links, c.safety.tip_weight), (9, 3.0));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn stack_hash_ignores_only_the_ik_choice() {
    let a = StackConfig::default();
    let mut b = a.clone();
    b.ik.solver = config::IkSolver::Pinv;
    assert_eq!(a.stack_hash(), b.stack_hash());
    b.rate_hz = 999.0;
    assert_ne!(a.stack_hash(), b.stack_hash());
}

/// `node.realtime` is `auto` by default, takes `"auto"`, `true` and `false`
/// (from a file or `--set`), round-trips, and refuses anything else in one
/// line that names the key.
#[test]
fn realtime_is_auto_by_default_and_takes_true_false_or_auto() {
    use config::RealtimeMode;
    assert_eq!(StackConfig::default().node.realtime, RealtimeMode::Auto);
    for (text, want) in [
        ("auto", RealtimeMode::Auto),
        ("\"auto\"", RealtimeMode::Auto),
        ("true", RealtimeMode::On),
        ("false", RealtimeMode::Off),
    ] {
        let c = StackConfig::load(None, &[format!("node.realtime={text}")]).unwrap();
        assert_eq!(c.node.realtime, want, "{text}");
        assert_eq!(StackConfig::from_toml(&c.to_toml()).unwrap(), c);
    }
    let err = StackConfig::load(None, &["node.realtime=sometimes".into()])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("node.realtime") && err.contains("auto") && !err.contains('\n'),
        "{err}"
    );
}

/// Deadlines and leads are times: the same config means the same time at
/// every rate, in whole periods rounded up. The old counts of cycles still
/// load, as that many periods at the configured rate, with one warning each.
#[test]
fn deadline_and_lead_are_times() {
    let at = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        StackConfig::load(None, &sets).unwrap()
    };
    let d = at(&[]);
    assert_eq!((d.deadline_ms, d.lead_ms), (3.0, 2.0));
    assert_eq!((d.deadline_cycles(), d.lead_cycles()), (3, 2));
    assert!(d.warnings.is_empty());
    for (rate, deadline, lead) in [(100, 1, 1), (1000, 3, 2), (3000, 9, 6), (10_000, 30, 20)] {
        let c = at(&[&format!("rate_hz={rate}")]);
        assert_eq!(
            (c.deadline_cycles(), c.lead_cycles()),
            (deadline, lead),
            "{rate} Hz"
        );
    }
    assert_eq!(at(&["lead_ms=0"]).lead_cycles(), 0);
    // Old keys: N periods, a warning naming the new key, and nothing old
    // written back (what the launcher passes its processes).
    let old = at(&["rate_hz=2000", "deadline_cycles=5", "lead_cycles=3"]);
    assert_eq!((old.deadline_ms, old.lead_ms), (2.5, 1.5));
    assert_eq!((old.deadline_cycles(), old.lead_cycles()), (5, 3));
    assert_eq!(old.warnings.len(), 2, "{:?}", old.warnings);
    assert!(old.warnings.iter().all(|w| !w.contains('\n')));
    assert!(
        old.warnings[0].contains("deadline_ms = 2.5"),
        "{}",
        old.warnings[0]
    );
    let written = old.to_toml();
    assert!(!written.contains("_cycles"), "{written}");
    let back = StackConfig::from_toml(&written).unwrap();
    assert_eq!((back.deadline_cycles(), back.lead_cycles()), (5, 3));
    assert!(back.warnings.is_empty());
    // From a file too.
    let dir = std::env::temp_dir().join(format!("polyarm-config-times-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("old.toml");
    std::fs::write(&file, "deadline_cycles = 50\n").unwrap();
    let c = StackConfig::load(Some(&file), &[]).unwrap();
    assert_eq!(
        (c.deadline_ms, c.deadline_cycles(), c.warnings.len()),
        (50.0, 50, 1)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A role that does not exist is refused in one line that names the key and
/// lists the four roles, from an override and from a file alike.
#[test]
fn an_unknown_role_is_refused_naming_the_key_and_the_roles() {
    let err = StackConfig::load(None, &[r#"link.roles=["arm_sim", "brain"]"#.into()])
        .unwrap_err()
        .to_string();
    assert!(err.contains("roles"), "{err}");
    assert!(
        err.contains("'brain' is not a role; the roles are arm_sim, safety, ik, planner"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    let toml = "[link]\nroles = [\"ik\", \"brain\"]\n";
    let err = StackConfig::from_toml(toml).unwrap_err().to_string();
    assert!(err.contains("'brain' is not a role"), "{err}");
}
