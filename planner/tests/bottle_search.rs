//! The bottle task (the paper's Fig. 8): the planner's search finds a stage
//! sequence, the sequence is safe, and the bottle is designed so that simpler
//! answers are not.

use kinematics::collision::{clearance, segment_distance, self_clearance};
use kinematics::{Arm, Structure};
use nalgebra::Vector2;
use planner::{Plan, PlanError, ProfileName, SceneError, SearchError, StageSpec, TaskSpec};

const LIMITS: [f64; 6] = [3.0; 6];

fn bottle() -> (TaskSpec, Arm) {
    (TaskSpec::load("bottle").unwrap(), Arm::new(6, 1.0).unwrap())
}

fn obstacles(task: &TaskSpec) -> Vec<Vec<Vector2<f64>>> {
    task.obstacles
        .iter()
        .map(|o| o.points.iter().map(|p| Vector2::new(p[0], p[1])).collect())
        .collect()
}

#[test]
fn search_finds_a_clear_sequence_for_both_profiles() {
    let (task, arm) = bottle();
    for profile in [ProfileName::Paper, ProfileName::Cycloid] {
        let plan = Plan::new(&task, arm, &LIMITS, Some(profile)).unwrap();
        let found = plan.search.as_ref().expect("stages come from the search");
        assert!(found.min_clearance_m >= task.search.clearance, "{found:?}");
        assert!(plan.stages.len() >= 4, "{} stages", plan.stages.len());
        // 3 s per stage, as in the paper.
        assert!(plan
            .stages
            .iter()
            .all(|s| (s.duration_s - 3.0).abs() < 1e-12));
        let ratio = plan.verify(&LIMITS, 0.002).unwrap();
        assert!(ratio <= 1.0, "{profile:?}: planned speed ratio {ratio}");
        // The structure changes the paper describes happen, and the tip ends on the point.
        assert!(plan
            .stage_specs
            .iter()
            .any(|s| matches!(s, StageSpec::Shrink { .. })));
        let end = plan.sample(plan.motion_s).unwrap().position;
        assert!((end - Vector2::new(5.4, 1.0)).norm() < 1e-9, "{end}");
        // Every sample of the plan keeps the search's clearance (5 ms steps).
        let obs = obstacles(&task);
        let (mut q, mut points) = (vec![0.0; 6], Vec::new());
        let mut worst = f64::INFINITY;
        for i in 0..=(plan.motion_s / 0.005) as usize {
            let s = plan.sample(i as f64 * 0.005).unwrap();
            Plan::joints_into(&s, &mut q).unwrap();
            arm.joint_positions_into(&q, &mut points);
            worst = worst.min(clearance(&points, &obs).min(self_clearance(&points)));
        }
        assert!(worst >= 0.9 * task.search.clearance, "clearance {worst}");
    }
}

#[test]
fn found_stages_replay_as_a_script() {
    let (task, arm) = bottle();
    let plan = Plan::new(&task, arm, &LIMITS, None).unwrap();
    let script = plan.scripted(&task);
    let text = toml::to_string(&script).unwrap();
    let reloaded = TaskSpec::parse("script", &text).unwrap();
    let replay = Plan::new(&reloaded, arm, &LIMITS, None).unwrap();
    assert!(replay.search.is_none(), "a script is not searched again");
    assert_eq!(replay.stages.len(), plan.stages.len());
    for t in [0.0, 4.5, 10.0, plan.motion_s] {
        let (a, b) = (plan.sample(t).unwrap(), replay.sample(t).unwrap());
        assert!((a.position - b.position).norm() < 1e-12, "t = {t}");
    }
    replay.verify(&LIMITS, 0.002).unwrap();
}

/// Why the bottle needs the search: a straight arm and a pure P6 both hit it.
#[test]
fn straight_in_and_pure_p6_collide() {
    let (task, arm) = bottle();
    let obs = obstacles(&task);
    let goal = Vector2::new(5.4, 1.0);
    let walls: Vec<_> = obs[0].windows(2).collect();
    assert!(
        walls
            .iter()
            .any(|w| segment_distance(Vector2::zeros(), goal, w[0], w[1]) == 0.0),
        "the straight line from the base to the point crosses the wall"
    );
    for mirrored in [false, true] {
        let p6 = Structure::arc(6, mirrored).unwrap();
        let params = p6.inverse(1.0, goal, 0.0).unwrap();
        let mut q = vec![0.0; 6];
        p6.joint_angles_into(&params, &mut q).unwrap();
        let mut points = Vec::new();
        arm.joint_positions_into(&q, &mut points);
        let c = clearance(&points, &obs);
        assert!(c <= 0.0, "{p6} reaches the point {c} m clear");
    }
}

#[test]
fn too_narrow_a_neck_fails_before_anything_moves() {
    let task = TaskSpec::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tests/fixtures/narrow-bottle.toml"
    ))
    .unwrap();
    let err = Plan::new(&task, Arm::new(6, 1.0).unwrap(), &LIMITS, None).unwrap_err();
    assert!(
        matches!(err, PlanError::Search(SearchError::NoPose { index: 1, .. })),
        "{err:?}"
    );
    let text = err.to_string();
    assert!(
        text.contains("no structure from P6 (P5L1 … P2L4, L1P5 … L4P2)"),
        "{text}"
    );
    assert!(!text.contains('\n'));
}

#[test]
fn a_scripted_sequence_that_misses_the_point_is_refused() {
    let (mut task, arm) = bottle();
    task.inspect = vec![[1.0, 3.0]];
    task.stages = vec![StageSpec::Hold { duration: 1.0 }];
    let plan = Plan::new(&task, arm, &LIMITS, None).unwrap();
    let err = plan.verify(&LIMITS, 0.002).unwrap_err();
    assert!(
        matches!(err, PlanError::MissesInspection { index: 1, .. }),
        "{err}"
    );
}

#[test]
fn bad_search_settings_are_typed_errors() {
    let (mut task, arm) = bottle();
    task.inspect = vec![[f64::NAN, 1.0]];
    let err = Plan::new(&task, arm, &LIMITS, None).unwrap_err();
    assert_eq!(
        err,
        PlanError::Scene(SceneError::BadInspection { index: 1 })
    );
    let (mut task, arm) = bottle();
    task.search.stage_duration = Some(-1.0);
    let err = Plan::new(&task, arm, &LIMITS, None).unwrap_err();
    assert!(err.to_string().contains("stage_duration"), "{err}");
    let (mut task, arm) = bottle();
    task.search.max_checks = 3;
    let err = Plan::new(&task, arm, &LIMITS, None).unwrap_err();
    assert!(
        matches!(err, PlanError::Search(SearchError::NoSequence { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("max_checks = 3"), "{err}");
}
