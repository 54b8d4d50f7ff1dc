//! Finds a stage sequence that brings the tip to each inspection point without
//! touching an obstacle or the arm itself.
//!
//! The search is best-first over arm configurations joined by the stages the
//! paper uses. From a configuration (structure P_m L_k, shape parameters):
//!
//! - a pure arc that has not been shaped yet may **rotate, then extend** to any
//!   (α, θ_rm) on a grid (α = −0.9…0.9 by 0.1, θ_rm by 10°);
//! - any structure with m ≥ 3 may **shrink**: P_m L_k to P_{m−1} L_{k+1}, L_k P_m
//!   to L_{k+1} P_{m−1}; a pure arc picks the order (unless `line_first = false`)
//!   and the new line's direction θ_rk from a 5° grid;
//! - a structure with a line may **advance** the tip along θ_rk by 0.5 … 3 l;
//! - any configuration may try the **final line** straight to the goal.
//!
//! A configuration is queued when its end pose is clear (cheap); the whole
//! motion of the stages that lead to it is sampled (40 samples per stage,
//! clearance from obstacles and between non-adjacent links ≥ `clearance`)
//! only when it is taken from the queue. The queue orders by stages so far
//! plus the remaining distance to the goal in link lengths, so the result has
//! few stages but is not guaranteed to be the shortest. Configurations are
//! merged on (arc links, order, tip to 5 cm, θ_rk to 5°), and at most `max_checks`
//! motions are sampled. Before any of this, every structure's pose at the
//! goal (θ_rk by 1°) is checked: if none is clear, no sequence can exist and
//! the search says so at once.
//!
//! Inspection points after the first are searched from where the previous one
//! left the arm. The found stages are plain [`StageSpec`]s: written into a task
//! file they replay the same plan.

mod chain;
mod clearance;
mod expand;
mod queue;

use std::collections::{BinaryHeap, HashSet};

use kinematics::Arm;
use nalgebra::Vector2;

pub use crate::error::SearchError;
pub use crate::plan::SearchReport;
use queue::Node;
use scene::{ProfileName, Scene, StageSpec, TaskSpec};

/// The found stages and the report.
#[derive(Debug, Clone)]
pub struct Found {
    pub stages: Vec<StageSpec>,
    pub report: SearchReport,
}

/// The search's settings, its scratch buffers and its counts.
struct Searcher<'a> {
    task: &'a TaskSpec,
    arm: Arm,
    limits: &'a [f64],
    profile: Option<ProfileName>,
    obstacles: Vec<Vec<Vector2<f64>>>,
    clearance: f64,
    duration: Option<f64>,
    joints: Vec<f64>,
    points: Vec<Vector2<f64>>,
    checked: usize,
    queued: usize,
    line_first: bool,
}

/// Searches for stages reaching every `task.inspect` point in order.
///
/// # Errors
/// [`SearchError`] (wrapped) when a point has no clear pose, no sequence is
/// found, or the settings are unusable; a [`crate::PlanError`] for a bad start.
pub fn find(
    task: &TaskSpec,
    scene: &Scene,
    speed_limits: &[f64],
    profile: Option<ProfileName>,
) -> Result<Found, crate::PlanError> {
    let arm = scene.arm;
    let scale = scene.metres_per_unit;
    let spec = &task.search;
    let clearance = spec.clearance * scale;
    if !clearance.is_finite() || clearance < 0.0 {
        return Err(SearchError::Settings {
            reason: format!("clearance {} must be finite and ≥ 0", spec.clearance),
        }
        .into());
    }
    if let Some(d) = spec.stage_duration {
        if !d.is_finite() || d <= 0.0 {
            return Err(SearchError::Settings {
                reason: format!("stage_duration {d} s must be > 0"),
            }
            .into());
        }
    }
    let mut searcher = Searcher {
        task,
        arm,
        limits: speed_limits,
        profile,
        obstacles: scene.obstacles.clone(),
        clearance,
        duration: spec.stage_duration,
        joints: vec![0.0; arm.links()],
        points: Vec::with_capacity(arm.links() + 1),
        checked: 0,
        queued: 0,
        line_first: spec.line_first,
    };
    let (structure, params) = (scene.start_structure, scene.start_params);
    let mut node = Node {
        structure,
        params,
        tip: structure.tip(arm.link_length(), &params),
        path: Vec::new(),
        pending: 0,
        before: (structure, params),
        path_clearance: searcher.pose_clearance(structure, &params),
        shaped: false,
        priority: 0.0,
    };
    for (i, goal) in scene.inspect.iter().enumerate() {
        searcher.goal_poses_exist(i + 1, node.structure, *goal)?;
        node = searcher.reach(i + 1, node, *goal, spec.max_checks)?;
    }
    // Back to the task's units.
    let stages = node
        .path
        .into_iter()
        .map(|stage| match stage {
            StageSpec::Line {
                target,
                duration,
                profile,
            } => StageSpec::Line {
                target: [target[0] / scale, target[1] / scale],
                duration,
                profile,
            },
            other => other,
        })
        .collect::<Vec<_>>();
    Ok(Found {
        report: SearchReport {
            queued: searcher.queued,
            checked: searcher.checked,
            min_clearance_m: node.path_clearance,
            stages: stages.len(),
        },
        stages,
    })
}

impl Searcher<'_> {
    fn l(&self) -> f64 {
        self.arm.link_length()
    }

    /// Best-first from `start` to inspection point `index` at `goal`, with at
    /// most `max_checks` motions sampled.
    fn reach(
        &mut self,
        index: usize,
        start: Node,
        goal: Vector2<f64>,
        max_checks: usize,
    ) -> Result<Node, SearchError> {
        let l = self.l();
        let d = self.duration;
        let mut queue = BinaryHeap::new();
        let mut seen = HashSet::new();
        queue.push(start);
        let checks_at_start = self.checked;
        while let Some(mut node) = queue.pop() {
            if node.pending > 0 {
                if self.checked - checks_at_start >= max_checks {
                    return Err(self.no_sequence(index, goal, checks_at_start, Some(max_checks)));
                }
                let stages = &node.path[node.path.len() - node.pending..];
                let Some((structure, params, c)) = self.check(node.before, stages) else {
                    continue;
                };
                node.structure = structure;
                node.params = params;
                node.pending = 0;
                node.path_clearance = node.path_clearance.min(c);
                if node.path.last().is_some_and(|s| is_goal_line(s, goal)) {
                    return Ok(node);
                }
            }
            if !seen.insert(node.merge_key()) {
                continue;
            }
            for child in self.expand(&node, goal, d, l) {
                queue.push(child);
            }
        }
        Err(self.no_sequence(index, goal, checks_at_start, None))
    }

    fn no_sequence(
        &self,
        index: usize,
        goal: Vector2<f64>,
        checks_at_start: usize,
        budget: Option<usize>,
    ) -> SearchError {
        SearchError::NoSequence {
            index,
            x: goal.x,
            y: goal.y,
            clearance: self.clearance,
            checked: self.checked - checks_at_start,
            queued: self.queued,
            budget: budget
                .map(|b| format!("; gave up at max_checks = {b}"))
                .unwrap_or_default(),
        }
    }
}

fn is_goal_line(stage: &StageSpec, goal: Vector2<f64>) -> bool {
    matches!(stage, StageSpec::Line { target, .. } if target[0] == goal.x && target[1] == goal.y)
}
