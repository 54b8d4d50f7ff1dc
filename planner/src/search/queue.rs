//! The search's queue entries: a configuration with the stages that lead to
//! it, ordered by priority, and the cell it is merged on.

use std::cmp::Ordering;
use std::f64::consts::PI;

use kinematics::{Order, ShapeParams, Structure};
use nalgebra::Vector2;
use scene::StageSpec;

use super::Searcher;

/// A configuration in the queue.
#[derive(Debug, Clone)]
pub(super) struct Node {
    pub(super) structure: Structure,
    pub(super) params: ShapeParams,
    pub(super) tip: Vector2<f64>,
    /// Stages from the search's start to here; the last `pending` are unchecked
    /// and start from `before`.
    pub(super) path: Vec<StageSpec>,
    pub(super) pending: usize,
    pub(super) before: (Structure, ShapeParams),
    /// Smallest clearance along the checked path.
    pub(super) path_clearance: f64,
    pub(super) shaped: bool,
    pub(super) priority: f64,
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

/// The cell a configuration is merged on: arc links, order, whether it was
/// shaped, the tip to 5 cm, and θ_rk (or, for a pure arc, extension and
/// rotation) to 5°.
pub(super) type MergeKey = (usize, bool, bool, i64, i64, i64);

impl Node {
    pub(super) fn merge_key(&self) -> MergeKey {
        let angle_cell = |a: f64| (a.rem_euclid(2.0 * PI) / 5f64.to_radians()).round() as i64 % 72;
        let shape_cell = if self.structure.line_links() > 0 {
            angle_cell(self.params.line_angle)
        } else {
            1000 * (self.params.extension / 0.05).round() as i64 + angle_cell(self.params.rotation)
        };
        (
            self.structure.arc_links(),
            self.structure.order() == Order::LineFirst,
            self.shaped,
            (self.tip.x / 0.05).round() as i64,
            (self.tip.y / 0.05).round() as i64,
            shape_cell,
        )
    }
}

impl Searcher<'_> {
    /// A child of `parent` reached by the `new` stages (not yet checked),
    /// queued with priority stages so far + distance to the goal in link lengths.
    pub(super) fn child(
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
}
