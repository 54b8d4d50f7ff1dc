//! Every shipped task parses, plans and stays within its limits; the plans match the paper.

use std::f64::consts::PI;

use kinematics::Arm;
use planner::task::BUILTIN;
use planner::{Plan, TaskSpec};

fn arm_for(task: &TaskSpec) -> Arm {
    Arm::new(task.links.unwrap_or(6), task.link_length.unwrap_or(1.0)).unwrap()
}

#[test]
fn every_shipped_task_file_matches_its_builtin_and_plans() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../tasks");
    let mut files = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            files += 1;
            let task = TaskSpec::load(path.to_str().unwrap()).unwrap();
            let builtin = BUILTIN
                .iter()
                .find(|(n, _)| *n == task.name)
                .expect("compiled in");
            assert_eq!(TaskSpec::parse(builtin.0, builtin.1).unwrap(), task);
            let arm = arm_for(&task);
            let limits = vec![3.0; arm.links()];
            let plan = Plan::new(&task, arm, &limits, None).unwrap();
            let ratio = plan.verify(&limits, 0.001).unwrap();
            assert!(ratio <= 1.0, "{}: planned speed ratio {ratio}", task.name);
        }
    }
    assert_eq!(files, BUILTIN.len());
}

#[test]
fn circle_plan_is_eqs_36_to_38() {
    let task = TaskSpec::load("circle").unwrap();
    let plan = Plan::new(&task, arm_for(&task), &[3.0; 3], None).unwrap();
    for i in 0..=300 {
        let t = i as f64 * 0.01;
        let phi = (1.0 + (t * PI / 3.0 - PI / 2.0).sin()) * PI;
        let s = plan.sample(t).unwrap();
        assert!((s.position.x - (1.0 + 0.5 * phi.cos())).abs() < 1e-12);
        assert!((s.position.y - (1.0 + 0.5 * phi.sin())).abs() < 1e-12);
    }
    let start = plan.sample(0.0).unwrap();
    assert!(start.velocity.norm() < 1e-12);
    assert!(plan.sample(3.0).unwrap().velocity.norm() < 1e-12);
}

#[test]
fn structure_change_plan_ends_as_p6l1() {
    let task = TaskSpec::load("structure-change").unwrap();
    let arm = arm_for(&task);
    let plan = Plan::new(&task, arm, &[3.0; 7], None).unwrap();
    assert_eq!(plan.stages[0].end_structure.to_string(), "P6L1");
    assert_eq!(plan.stages[0].duration_s, 2.0);
    // The tip stays put through the change.
    let tip0 = plan.sample(0.0).unwrap().position;
    for i in 0..=200 {
        let s = plan.sample(i as f64 * 0.01).unwrap();
        assert!((s.position - tip0).norm() < 1e-12);
        let mut q = [0.0; 7];
        Plan::joints_into(&s, &mut q).unwrap();
        assert!((arm.tip(&q) - tip0).norm() < 1e-12);
    }
}

#[test]
fn missing_durations_come_from_the_limits() {
    let text = r#"
        name = "t"
        links = 4
        [start]
        structure = "P4"
        extension = 0.0
        [[stage]]
        kind = "shape"
        extension = 0.5
        rotation = 1.0
    "#;
    let task = TaskSpec::parse("t", text).unwrap();
    let arm = Arm::new(4, 1.0).unwrap();
    for limit in [0.5, 1.0, 2.0] {
        let plan = Plan::new(&task, arm, &[limit; 4], None).unwrap();
        let ratio = plan.verify(&[limit; 4], 0.001).unwrap();
        // Sized to use 90 % of the limit, rounded up to 10 ms.
        assert!(
            ratio <= 0.9 + 1e-9 && ratio > 0.85,
            "limit {limit}: ratio {ratio}"
        );
    }
}

#[test]
fn bad_tasks_are_refused_with_the_reason() {
    let arm = Arm::new(6, 1.0).unwrap();
    let cases = [
        ("name = \"x\"\n[start]\nstructure = \"P6\"\nextension = 0.0\n[[stage]]\nkind = \"line\"\ntarget = [10.0, 0.0]\n", "reach"),
        ("name = \"x\"\n[start]\nstructure = \"P3L2\"\nextension = 0.0\n[[stage]]\nkind = \"hold\"\nduration = 1.0\n", "5 links"),
        ("name = \"x\"\n[start]\nstructure = \"P6\"\n[[stage]]\nkind = \"hold\"\nduration = 1.0\n", "tip"),
        ("name = \"x\"\n[start]\nstructure = \"P6\"\nextension = 0.0\n[[stage]]\nkind = \"circle\"\ncentre = [0.0, 0.0]\nradius = 1.0\n", "starts at"),
        ("name = \"x\"\n[start]\nstructure = \"P6\"\nextension = 0.0\n[[stage]]\nkind = \"hold\"\nduration = -1.0\n", "duration"),
    ];
    for (text, needle) in cases {
        let err = TaskSpec::parse("x", text)
            .map_err(|e| e.to_string())
            .and_then(|t| Plan::new(&t, arm, &[3.0; 6], None).map_err(|e| e.to_string()))
            .unwrap_err();
        assert!(err.contains(needle), "{needle}: {err}");
    }
    assert!(TaskSpec::parse("x", "name = \"x\"\nbogus = 1\n")
        .unwrap_err()
        .to_string()
        .contains("bogus"));
}
