//! The soak users run as `polyarm run --task point --duration 600`, shortened
//! to 20 s: no lost cycle, no process's RSS growing past its first sample by
//! more than the bound, and no file added to /dev/shm after start-up.

mod common;

use common::*;

#[test]
fn twenty_second_soak_grows_nothing() {
    let _guard = serial();
    let ns = namespace("soak");
    let (code, s, _) = run_stack(
        &ns,
        &[
            "--task",
            "point",
            "--duration",
            "20",
            "--sample-every",
            "5",
            "--no-figures",
            "--set",
            "deadline_ms=50",
        ],
    );
    assert_eq!(code, 0, "{s:#}");
    assert_eq!(s["ok"], true, "{:?}", s["problems"]);
    assert_eq!(s["lost_cycles"], 0);
    assert!(s["cycles"].as_u64().unwrap() >= 20_000);
    let mem = &s["memory"];
    let samples = mem["sample_times_s"].as_array().unwrap().len();
    assert!(samples >= 3, "{samples} endurance samples");
    let bound = s["rss_growth_bound_kib"].as_u64().unwrap();
    let growth = mem["rss_growth_kib"].as_object().unwrap();
    assert_eq!(growth.len(), 4, "{growth:?}");
    for (role, g) in growth {
        let g = g.as_u64().unwrap();
        assert!(g <= bound, "{role} grew {g} KiB (bound {bound})");
        let rss = mem["rss_samples_kib"][role].as_array().unwrap();
        assert_eq!(rss.len(), samples, "{role}");
        assert!(
            rss.iter().all(|v| v.as_u64().unwrap() > 1024),
            "{role}: {rss:?}"
        );
    }
    assert_eq!(
        mem["shm_files_added"].as_array().unwrap().len(),
        0,
        "{mem:#}"
    );
    assert_no_leftovers(&ns);
}
