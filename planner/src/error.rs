//! The planner's errors: why a plan could not be made or run safely, and why
//! the stage search found no sequence (a plan's error wraps the search's).

use scene::SceneError;
use thiserror::Error;

/// Why a plan could not be made or would not be safe to run.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PlanError {
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error("stage {stage} ({kind}): {reason}")]
    Stage {
        stage: usize,
        kind: &'static str,
        reason: String,
    },
    #[error("task repeats, but its last stage ends {gap:.3e} rad away from its start")]
    NotPeriodic { gap: f64 },
    #[error(
        "the plan hits an obstacle at t = {t:.3} s (stage {stage}): clearance {clearance:.4} m"
    )]
    Collision {
        t: f64,
        stage: usize,
        clearance: f64,
    },
    #[error("the plan folds the arm onto itself at t = {t:.3} s (stage {stage}): links {first} and {second} are {clearance:.4} m apart")]
    SelfCollision {
        t: f64,
        stage: usize,
        first: usize,
        second: usize,
        clearance: f64,
    },
    #[error("the stages never bring the tip within {tolerance:.0e} m of inspection point {index} ({x:.3}, {y:.3}): nearest {nearest:.4} m")]
    MissesInspection {
        index: usize,
        x: f64,
        y: f64,
        nearest: f64,
        tolerance: f64,
    },
    #[error(transparent)]
    Search(#[from] SearchError),
}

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

/// [`PlanError::Stage`]: stage `stage`, of kind `kind`, failed for `reason`.
pub(crate) fn stage_err(stage: usize, kind: &'static str, reason: impl ToString) -> PlanError {
    PlanError::Stage {
        stage,
        kind,
        reason: reason.to_string(),
    }
}
