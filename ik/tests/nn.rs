//! The committed networks: their hashes hold, the Rust inference gives what
//! scikit-learn gave when it trained them, and a changed or broken file is
//! refused with a typed error.

use ik::{Network, NnError, NnIk};
use kinematics::{Arm, Structure};
use nalgebra::Vector2;

const FILES: [(usize, &str); 3] = [
    (3, include_str!("../nn/vsrp-nn-n3.json")),
    (6, include_str!("../nn/vsrp-nn-n6.json")),
    (24, include_str!("../nn/vsrp-nn-n24.json")),
];

#[test]
fn committed_networks_check_and_match_scikit_learn() {
    for (n, text) in FILES {
        let net = Network::parse(text).unwrap();
        assert_eq!(net.arc_links(), (2, n));
        assert_eq!(net.parameters(), 7 * net.hidden() + 3);
        let doc: serde_json::Value = serde_json::from_str(text).unwrap();
        let inputs = doc["training"]["check_inputs"].as_array().unwrap();
        let outputs = doc["training"]["check_outputs"].as_array().unwrap();
        assert_eq!(inputs.len(), 16);
        for (i, o) in inputs.iter().zip(outputs) {
            let v = |x: &serde_json::Value, k: usize| x[k].as_f64().unwrap();
            let (alpha, theta) = net.infer(v(i, 0), v(i, 1), v(i, 2) as usize);
            assert!(
                (alpha - v(o, 0)).abs() < 1e-12,
                "n {n}: α {alpha} vs {}",
                v(o, 0)
            );
            let theta_sk = v(o, 2).atan2(v(o, 1));
            assert!(
                (theta - theta_sk).abs() < 1e-12,
                "n {n}: θ {theta} vs {theta_sk}"
            );
        }
    }
}

#[test]
fn built_in_network_is_the_smallest_that_covers_n() {
    assert_eq!(Network::built_in(2).unwrap().arc_links(), (2, 3));
    assert_eq!(Network::built_in(4).unwrap().arc_links(), (2, 6));
    assert_eq!(Network::built_in(24).unwrap().arc_links(), (2, 24));
    assert!(matches!(
        Network::built_in(25),
        Err(NnError::NotCovered {
            links: 25,
            largest: 24
        })
    ));
    let arm = Arm::new(7, 1.0).unwrap();
    assert!(NnIk::new(&arm, Network::built_in(6).unwrap()).is_err());
}

#[test]
fn a_changed_or_broken_file_is_refused() {
    let text = FILES[1].1;
    // One weight changed in its last digits: the hash no longer fits.
    let mut doc: serde_json::Value = serde_json::from_str(text).unwrap();
    let w = doc["w1"][0][0].as_f64().unwrap();
    doc["w1"][0][0] = serde_json::json!(w * (1.0 + 1e-15) + 1e-300);
    assert!(matches!(
        Network::parse(&doc.to_string()),
        Err(NnError::Hash { .. })
    ));
    let mut wrong = doc.clone();
    wrong["format"] = serde_json::json!("other/2");
    assert!(matches!(
        Network::parse(&wrong.to_string()),
        Err(NnError::Format { .. })
    ));
    let mut short = serde_json::from_str::<serde_json::Value>(text).unwrap();
    short["b1"].as_array_mut().unwrap().pop();
    assert!(matches!(
        Network::parse(&short.to_string()),
        Err(NnError::Shape { .. })
    ));
    assert!(matches!(Network::parse("{"), Err(NnError::Parse { .. })));
    assert!(matches!(
        Network::load(std::path::Path::new("/nonexistent/nn.json")),
        Err(NnError::Read { .. })
    ));
    // The untouched file still reads.
    assert!(Network::parse(text).is_ok());
}

#[test]
fn network_shape_is_near_but_not_at_the_exact_inverse() {
    // The network approximates eq 23; the exact inverse is the reference.
    let arm = Arm::new(6, 1.0).unwrap();
    let nn = NnIk::new(&arm, Network::built_in(6).unwrap()).unwrap();
    let s = Structure::arc(6, false).unwrap();
    let target = Vector2::new(2.5, 2.0);
    let exact = s.inverse(1.0, target, 0.0).unwrap();
    let approx = nn.shape(&s, target, 0.0, 0.0).unwrap();
    let da = (approx.extension - exact.extension).abs();
    let dt = (approx.rotation - exact.rotation).abs();
    assert!(da > 1e-9 && da < 0.2, "α off by {da}");
    assert!(dt < 0.2, "θ_rm off by {dt}");
    // Out of reach is refused, as by the exact inverse.
    assert!(nn.shape(&s, Vector2::new(7.0, 0.0), 0.0, 0.0).is_err());
    assert!(nn.shape(&s, Vector2::new(f64::NAN, 0.0), 0.0, 0.0).is_err());
}
