//! Figures of a run, drawn after the processes have ended from the recording
//! (`run.mcap`, its `/arm/trace` channel) and the plan: stage snapshots (the paper's Fig. 8 b–h), joint angles,
//! velocities and accelerations (Figs. 6–7), the tip path against the plan,
//! and an animated GIF; and the bench's percentile chart. Pure-Rust plotters
//! with the embedded DejaVu Sans.
//!
//! [`arm`] draws the arm in its scene (snapshots, GIF), [`series`] the time
//! series (joints, tip), [`bench_chart`] the latency percentiles.

mod arm;
mod bench_chart;
mod series;

use arm::{draw_gif, draw_snapshots};
pub use bench_chart::draw_percentiles;
use series::{draw_joints, draw_tip};

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{anyhow, bail, Context};
use planner::Plan;
use plotters::style::FontStyle;

/// Joints drawn in the joint plots; more would be unreadable lines.
pub(crate) const MAX_PLOTTED_JOINTS: usize = 12;
/// Frames in the GIF, at most.
pub(crate) const MAX_FRAMES: usize = 150;
/// Simulated time between GIF frames, at least; shown at twice real time.
pub(crate) const FRAME_STEP_S: f64 = 0.2;

static FONT: Once = Once::new();

pub(crate) fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
        // A font that fails to parse only loses the text, never the run.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// The recorded run, column by column.
pub struct Record {
    /// Task time of each row, s: the plan's clock, which stands still while
    /// the arm brakes (tick time would drift from the plan after a stall and
    /// show that drift as tip error).
    pub t: Vec<f64>,
    pub q: Vec<Vec<f64>>,
    pub qd: Vec<Vec<f64>>,
    pub qdd: Vec<Vec<f64>>,
    pub tip: Vec<[f64; 2]>,
}

impl Record {
    /// The columns of a recording's `/arm/trace` rows, at task time
    /// `run_cycle`·`dt`.
    pub fn from_traces(rows: &[record::TraceRow], dt: f64) -> Self {
        Record {
            t: rows.iter().map(|r| r.run_cycle as f64 * dt).collect(),
            q: rows.iter().map(|r| r.q.clone()).collect(),
            qd: rows.iter().map(|r| r.qd.clone()).collect(),
            qdd: rows.iter().map(|r| r.qdd.clone()).collect(),
            tip: rows.iter().map(|r| [r.tip.x, r.tip.y]).collect(),
        }
    }

    pub(crate) fn row_at(&self, t: f64) -> usize {
        self.t.partition_point(|&x| x < t).min(self.t.len() - 1)
    }
}

/// The files written, in the order the summary lists them.
pub fn draw_all(
    dir: &Path,
    plan: &Plan,
    record: &Record,
    speed_limits: &[f64],
) -> anyhow::Result<Vec<PathBuf>> {
    register_font();
    let snapshots = dir.join("snapshots.png");
    let joints = dir.join("joints.png");
    let tip = dir.join("tip.png");
    let gif = dir.join("motion.gif");
    draw_snapshots(&snapshots, plan, record).context("snapshots.png")?;
    draw_joints(&joints, plan, record, speed_limits).context("joints.png")?;
    draw_tip(&tip, plan, record).context("tip.png")?;
    draw_gif(&gif, plan, record).context("motion.gif")?;
    Ok(vec![snapshots, joints, tip, gif])
}

/// A chart of the world, x and y in metres.
pub(crate) type WorldChart<'a, DB> = plotters::chart::ChartContext<
    'a,
    DB,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::types::RangedCoordf64,
        plotters::coord::types::RangedCoordf64,
    >,
>;

/// A red cross at each of the scene's inspection points.
pub(crate) fn draw_inspection_points<DB: plotters::prelude::DrawingBackend>(
    chart: &mut WorldChart<'_, DB>,
    plan: &Plan,
) -> anyhow::Result<()> {
    use plotters::prelude::*;
    for p in &plan.scene.inspect {
        chart
            .draw_series(std::iter::once(Cross::new(
                (p.x, p.y),
                5,
                RED.stroke_width(2),
            )))
            .map_err(err)?;
    }
    Ok(())
}

pub(crate) fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e:?}")
}
