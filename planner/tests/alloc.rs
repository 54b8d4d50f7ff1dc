//! The planner's cycle (plan sample, tip error, joints of the sample) makes no
//! heap allocation after warm-up, for every shipped task.

use bus::alloc_count::{count, Counting};
use kinematics::Arm;
use planner::{Plan, TaskSpec};

#[global_allocator]
static ALLOC: Counting = Counting;

#[test]
fn a_planner_cycle_allocates_nothing() {
    for name in ["bottle", "circle", "structure-change", "point"] {
        let task = TaskSpec::load(name).unwrap();
        let arm = Arm::new(task.links.unwrap_or(6), 1.0).unwrap();
        let limits = vec![3.0; arm.links()];
        let plan = Plan::new(&task, arm, &limits, None).unwrap();
        let mut joints = plan.start_joints().to_vec();
        let end = plan.motion_s.min(30.0);
        let cycles = (end / 0.001) as usize;
        // Warm-up: the first sample of each stage.
        for stage in &plan.stages {
            let _ = plan.sample(stage.start_s).unwrap();
        }
        let (allocations, tips) = count(|| {
            let mut sum = 0.0;
            for c in 0..cycles {
                let s = plan.sample(c as f64 * 0.001).unwrap();
                sum += (arm.tip(&joints) - s.position).norm();
                Plan::joints_into(&s, &mut joints).unwrap();
            }
            sum
        });
        assert!(tips.is_finite());
        assert_eq!(
            allocations, 0,
            "{name}: {allocations} allocations in {cycles} cycles"
        );
    }
}
