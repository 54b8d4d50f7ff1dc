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

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashSet};
use std::f64::consts::PI;

use kinematics::{collision, Arm, Order, ShapeParams, Structure};
use nalgebra::Vector2;
use serde::Serialize;
use thiserror::Error;

use crate::plan::Plan;
use scene::{ProfileName, Scene, StageSpec, StartSpec, TaskSpec, Units};

/// Samples per stage when a motion is checked.
const SAMPLES_PER_STAGE: usize = 40;

/// Why no sequence was found.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SearchError {
    #[error("inspection point {index} ({x:.3}, {y:.3}): no structure from {from} ({to}) holds the tip there {clearance} m clear of the obstacles and itself (best: {best})")]
    NoPose {
        index: usize,
        x: f64,
        y: f64,
        from: String,
        /// The structures it can shrink into, one range per order.
        to: String,
        clearance: f64,
        best: String,
    },
    #[error("inspection point {index} ({x:.3}, {y:.3}): no sequence of rotate, extend, shrink and line stages reaches it {clearance} m clear ({checked} motions checked, {queued} configurations queued{budget})")]
    NoSequence {
        index: usize,
        x: f64,
        y: f64,
        clearance: f64,
        checked: usize,
        queued: usize,
        budget: String,
    },
    #[error("search settings: {reason}")]
    Settings { reason: String },
}

/// What the search did, for the planner's report.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SearchReport {
    /// Configurations put in the queue (end pose clear).
    pub queued: usize,
    /// Stage motions sampled in full.
    pub checked: usize,
    /// Smallest clearance of the found stages (obstacles and self), m.
    pub min_clearance_m: f64,
    pub stages: usize,
}

/// The found stages and the report.
#[derive(Debug, Clone)]
pub struct Found {
    pub stages: Vec<StageSpec>,
    pub report: SearchReport,
}

#[derive(Debug, Clone)]
struct Node {
    structure: Structure,
    params: ShapeParams,
    tip: Vector2<f64>,
    /// Stages from the search's start to here; the last `pending` are unchecked
    /// and start from `before`.
    path: Vec<StageSpec>,
    pending: usize,
    before: (Structure, ShapeParams),
    /// Smallest clearance along the checked path.
    path_clearance: f64,
    shaped: bool,
    priority: f64,
}

impl PartialEq for Node {
    fn eq(&self, other: &Self) -> bool {
        self.priority == other.priority
    }
}
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Node {
    // Lowest priority first from the max-heap.
    fn cmp(&self, other: &Self) -> Ordering {
        other.priority.total_cmp(&self.priority)
    }
}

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

    /// min(obstacle clearance, self clearance) of one pose; −∞ if it has no joints.
    fn pose_clearance(&mut self, structure: Structure, params: &ShapeParams) -> f64 {
        if structure
            .joint_angles_into(params, &mut self.joints)
            .is_err()
        {
            return f64::NEG_INFINITY;
        }
        self.arm
            .joint_positions_into(&self.joints, &mut self.points);
        let obstacles = collision::clearance(&self.points, &self.obstacles);
        obstacles.min(collision::self_clearance(&self.points))
    }

    fn pose_at(
        &mut self,
        structure: Structure,
        tip: Vector2<f64>,
        line_angle: f64,
    ) -> Option<(ShapeParams, f64)> {
        let params = structure.inverse(self.l(), tip, line_angle).ok()?;
        let c = self.pose_clearance(structure, &params);
        Some((params, c))
    }

    /// The orders `s` may shrink into: a pure arc either (unless the task
    /// turns line-first changes off), a structure with a line its own.
    fn shrink_orders(&self, s: Structure) -> &'static [Order] {
        match (s.line_links(), s.order()) {
            (0, _) if self.line_first => &[Order::ArcFirst, Order::LineFirst],
            (0, _) | (_, Order::ArcFirst) => &[Order::ArcFirst],
            (_, Order::LineFirst) => &[Order::LineFirst],
        }
    }

    /// The start and every structure it can shrink into, largest arc first:
    /// from a pure arc P_n (or P̄_n) both chains P_{n−1} L_1 … P_2 L_{n−2} and
    /// L_1 P_{n−1} … L_{n−2} P_2; from a structure with a line, its own order.
    fn chain(&self, start: Structure) -> Vec<Structure> {
        let orders = self.shrink_orders(start);
        let mut out = vec![start];
        for m in (2..start.arc_links()).rev() {
            for &order in orders {
                if let Ok(s) = Structure::new(m, start.links() - m, order, start.mirrored()) {
                    out.push(s);
                }
            }
        }
        out
    }

    fn goal_poses_exist(
        &mut self,
        index: usize,
        start: Structure,
        goal: Vector2<f64>,
    ) -> Result<(), SearchError> {
        let chain = self.chain(start);
        let mut best = (f64::NEG_INFINITY, String::from("none reaches it"));
        for s in &chain {
            let angles = if s.line_links() == 0 { 1 } else { 360 };
            for a in 0..angles {
                let theta = (a as f64).to_radians() - PI;
                if let Some((_, c)) = self.pose_at(*s, goal, theta) {
                    if c >= self.clearance {
                        return Ok(());
                    }
                    if c > best.0 {
                        best = (
                            c,
                            if s.line_links() == 0 {
                                format!("{s}, clearance {c:.3} m")
                            } else {
                                format!(
                                    "{s} at θ_rk = {:.0}°, clearance {c:.3} m",
                                    theta.to_degrees()
                                )
                            },
                        );
                    }
                }
            }
        }
        Err(SearchError::NoPose {
            index,
            x: goal.x,
            y: goal.y,
            from: start.to_string(),
            to: chain_ranges(&chain),
            clearance: self.clearance,
            best: best.1,
        })
    }

    /// Samples the stages `path[path.len() − pending ..]` from `from`; the end state
    /// and the smallest clearance if every sample keeps `clearance`.
    fn check(
        &mut self,
        (structure, params): (Structure, ShapeParams),
        stages: &[StageSpec],
    ) -> Option<(Structure, ShapeParams, f64)> {
        self.checked += 1;
        let sub = TaskSpec {
            name: "search".into(),
            description: String::new(),
            links: None,
            link_length: None,
            units: Units::M,
            profile: self.task.profile,
            repeat: false,
            settle_s: 0.0,
            start: StartSpec {
                structure: structure.to_string(),
                extension: Some(params.extension),
                rotation: Some(params.rotation),
                line_angle: params.line_angle,
                tip: None,
            },
            stages: stages.to_vec(),
            obstacles: Vec::new(),
            inspect: Vec::new(),
            search: Default::default(),
        };
        let from = Scene::new(&sub, self.arm).ok()?;
        let plan = Plan::with_stages(&sub, from, self.limits, self.profile, stages).ok()?;
        let mut worst = f64::INFINITY;
        for stage in &plan.stages {
            for i in 0..=SAMPLES_PER_STAGE {
                let t = stage.start_s + stage.duration_s * i as f64 / SAMPLES_PER_STAGE as f64;
                let sample = plan.sample(t).ok()?;
                let c = self.pose_clearance(sample.structure, &sample.params);
                if c < self.clearance {
                    return None;
                }
                worst = worst.min(c);
            }
        }
        Some((plan.end_structure, plan.end_params, worst))
    }

    fn child(
        &mut self,
        parent: &Node,
        new: Vec<StageSpec>,
        structure: Structure,
        params: ShapeParams,
        goal: Vector2<f64>,
        shaped: bool,
    ) -> Node {
        self.queued += 1;
        let tip = structure.tip(self.l(), &params);
        let mut path = parent.path.clone();
        let pending = new.len();
        path.extend(new);
        Node {
            structure,
            params,
            tip,
            priority: path.len() as f64 + (goal - tip).norm() / self.l(),
            path,
            pending,
            before: (parent.structure, parent.params),
            path_clearance: parent.path_clearance,
            shaped,
        }
    }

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
            let angle_cell =
                |a: f64| (a.rem_euclid(2.0 * PI) / 5f64.to_radians()).round() as i64 % 72;
            let shape_cell = if node.structure.line_links() > 0 {
                angle_cell(node.params.line_angle)
            } else {
                1000 * (node.params.extension / 0.05).round() as i64
                    + angle_cell(node.params.rotation)
            };
            let key = (
                node.structure.arc_links(),
                node.structure.order() == Order::LineFirst,
                node.shaped,
                (node.tip.x / 0.05).round() as i64,
                (node.tip.y / 0.05).round() as i64,
                shape_cell,
            );
            if !seen.insert(key) {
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

    fn expand(&mut self, node: &Node, goal: Vector2<f64>, d: Option<f64>, l: f64) -> Vec<Node> {
        let mut out = Vec::new();
        let (s, p) = (node.structure, node.params);
        // The final line, from anywhere.
        if let Some((end, c)) = self.pose_at(s, goal, p.line_angle) {
            if c >= self.clearance {
                let stage = StageSpec::Line {
                    target: [goal.x, goal.y],
                    duration: d,
                    profile: None,
                };
                out.push(self.child(node, vec![stage], s, end, goal, node.shaped));
            }
        }
        if s.line_links() == 0 && !node.shaped {
            for ai in 0..19 {
                let alpha = -0.9 + 0.1 * ai as f64;
                for ri in 0..36 {
                    let theta = p.rotation + (ri as f64 * 10.0).to_radians();
                    let theta = kinematics::unwrap_angle(theta, p.rotation);
                    let end = ShapeParams::new(alpha, theta, p.line_angle);
                    let mid = ShapeParams::new(p.extension, theta, p.line_angle);
                    if self.pose_clearance(s, &end) < self.clearance
                        || self.pose_clearance(s, &mid) < self.clearance
                    {
                        continue;
                    }
                    let mut stages = Vec::new();
                    if ri != 0 {
                        stages.push(StageSpec::Shape {
                            extension: None,
                            rotation: Some(theta),
                            line_angle: None,
                            duration: d,
                            profile: None,
                        });
                    }
                    if (alpha - p.extension).abs() > 1e-9 {
                        stages.push(StageSpec::Shape {
                            extension: Some(alpha),
                            rotation: None,
                            line_angle: None,
                            duration: d,
                            profile: None,
                        });
                    }
                    if !stages.is_empty() {
                        out.push(self.child(node, stages, s, end, goal, true));
                    }
                }
            }
        }
        if s.arc_links() >= 3 {
            let pure = s.line_links() == 0;
            let angles: Vec<f64> = if pure {
                (0..72)
                    .map(|i| (i as f64 * 5.0).to_radians() - PI)
                    .collect()
            } else {
                vec![p.line_angle]
            };
            for &order in self.shrink_orders(s) {
                for &a in &angles {
                    let mut from = p;
                    from.line_angle = a;
                    let Ok(change) = kinematics::StructureChange::shrink_to(l, s, from, order)
                    else {
                        continue;
                    };
                    let (to_s, to_p) = (change.to_structure(), change.to_params());
                    if self.pose_clearance(to_s, &to_p) < self.clearance {
                        continue;
                    }
                    let stage = StageSpec::Shrink {
                        line_angle: pure.then_some(a),
                        line_first: pure && order == Order::LineFirst,
                        duration: d,
                        profile: None,
                    };
                    out.push(self.child(node, vec![stage], to_s, to_p, goal, true));
                }
            }
        }
        if s.line_links() > 0 {
            let dir = Vector2::new(p.line_angle.cos(), p.line_angle.sin());
            for step in [0.5, 1.0, 1.5, 2.0, 2.5, 3.0] {
                let target = node.tip + dir * step * l;
                let Some((end, c)) = self.pose_at(s, target, p.line_angle) else {
                    continue;
                };
                if c < self.clearance {
                    continue;
                }
                let stage = StageSpec::Line {
                    target: [target.x, target.y],
                    duration: d,
                    profile: None,
                };
                out.push(self.child(node, vec![stage], s, end, goal, true));
            }
        }
        out
    }
}

/// "P5L1 … P2L4, L1P5 … L4P2": the chain below its start, one range per order.
fn chain_ranges(chain: &[Structure]) -> String {
    let ranges: Vec<String> = [Order::ArcFirst, Order::LineFirst]
        .iter()
        .filter_map(|&o| {
            let mut of = chain[1.min(chain.len())..]
                .iter()
                .filter(|s| s.order() == o);
            let first = of.next()?;
            Some(match of.next_back() {
                Some(last) => format!("{first} … {last}"),
                None => first.to_string(),
            })
        })
        .collect();
    if ranges.is_empty() {
        "it cannot shrink".into()
    } else {
        ranges.join(", ")
    }
}

fn is_goal_line(stage: &StageSpec, goal: Vector2<f64>) -> bool {
    matches!(stage, StageSpec::Line { target, .. } if target[0] == goal.x && target[1] == goal.y)
}
