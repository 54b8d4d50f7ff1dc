//! The line-first task (tasks/line-first.toml): only a line-first sequence
//! reaches its point, the search finds one, and the found plan is safe.

use kinematics::collision::{clearance, self_clearance};
use kinematics::{enumerate, Arm, Order, Structure};
use nalgebra::Vector2;
use planner::{Plan, PlanError, SearchError, StageSpec, TaskSpec};

const LIMITS: [f64; 6] = [3.0; 6];

fn task() -> (TaskSpec, Arm, Vec<Vec<Vector2<f64>>>) {
    let task = TaskSpec::load("line-first").unwrap();
    let obstacles = task
        .obstacles
        .iter()
        .map(|o| o.points.iter().map(|p| Vector2::new(p[0], p[1])).collect())
        .collect();
    (task, Arm::new(6, 1.0).unwrap(), obstacles)
}

/// Best clearance of `s` with its tip on `goal`, θ_rk by 1°.
fn best_goal_clearance(
    s: Structure,
    arm: &Arm,
    obs: &[Vec<Vector2<f64>>],
    goal: Vector2<f64>,
) -> f64 {
    let (mut q, mut pts) = (vec![0.0; 6], Vec::new());
    let mut best = f64::NEG_INFINITY;
    for a in 0..360 {
        let Ok(p) = s.inverse(1.0, goal, f64::from(a).to_radians()) else {
            continue;
        };
        s.joint_angles_into(&p, &mut q).unwrap();
        arm.joint_positions_into(&q, &mut pts);
        best = best.max(clearance(&pts, obs).min(self_clearance(&pts)));
    }
    best
}

#[test]
fn only_line_first_structures_hold_the_tip_on_the_point() {
    let (task, arm, obs) = task();
    let goal = Vector2::new(task.inspect[0][0], task.inspect[0][1]);
    let c = task.search.clearance;
    // From P̄6 the mirrored structures are the reachable ones.
    let (mut arc_first, mut line_first) = (f64::NEG_INFINITY, f64::NEG_INFINITY);
    for s in enumerate(6).into_iter().filter(Structure::mirrored) {
        let best = best_goal_clearance(s, &arm, &obs, goal);
        if s.order() == Order::LineFirst {
            line_first = line_first.max(best);
        } else {
            arc_first = arc_first.max(best);
        }
    }
    assert!(arc_first < c, "an arc-first pose is {arc_first} m clear");
    assert!(
        line_first >= 2.0 * c,
        "best line-first pose {line_first} m clear"
    );

    // The arc-first search (as before line-first changes) says so at once.
    let mut arc_only = task.clone();
    arc_only.search.line_first = false;
    match Plan::new(&arc_only, arm, &LIMITS, None) {
        Err(PlanError::Search(SearchError::NoPose { .. })) => {}
        other => panic!("arc-first search: {:?}", other.map(|p| p.stage_specs)),
    }
}

#[test]
fn search_finds_a_safe_line_first_sequence() {
    let (task, arm, obs) = task();
    let plan = Plan::new(&task, arm, &LIMITS, None).unwrap();
    let found = plan.search.as_ref().expect("stages come from the search");
    assert!(found.min_clearance_m >= task.search.clearance, "{found:?}");
    assert!(plan.stage_specs.iter().any(|s| matches!(
        s,
        StageSpec::Shrink {
            line_first: true,
            ..
        }
    )));
    let ratio = plan.verify(&LIMITS, 0.002).unwrap();
    assert!(ratio <= 1.0, "planned speed ratio {ratio}");
    let goal = Vector2::new(task.inspect[0][0], task.inspect[0][1]);
    let end = plan.sample(plan.motion_s).unwrap();
    assert!((end.position - goal).norm() < 1e-9, "{}", end.position);
    assert_eq!(end.structure.order(), Order::LineFirst);
    assert!(end.structure.mirrored());
    // Every 5 ms of the plan: the joints' tip is the plan's, and the arm keeps
    // 0.9 of the search's clearance (it checks 40 samples per stage).
    let (mut q, mut pts) = (vec![0.0; 6], Vec::new());
    let (mut worst, mut tip_error): (f64, f64) = (f64::INFINITY, 0.0);
    let mut line_first_samples = 0;
    for i in 0..=(plan.motion_s / 0.005) as usize {
        let s = plan.sample(i as f64 * 0.005).unwrap();
        Plan::joints_into(&s, &mut q).unwrap();
        arm.joint_positions_into(&q, &mut pts);
        worst = worst.min(clearance(&pts, &obs).min(self_clearance(&pts)));
        tip_error = tip_error.max((arm.tip(&q) - s.position).norm());
        line_first_samples += usize::from(s.structure.order() == Order::LineFirst);
    }
    assert!(worst >= 0.9 * task.search.clearance, "clearance {worst}");
    assert!(tip_error < 1e-9, "tip error {tip_error}");
    assert!(line_first_samples > 0);
}
