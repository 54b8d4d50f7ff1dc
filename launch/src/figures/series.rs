//! Time series of a run: joint angles, velocities and accelerations (Figs. 6–7)
//! and the tip path against the plan.

use std::path::Path;

use nalgebra::Vector2;
use planner::Plan;
use plotters::prelude::*;

use super::arm::world_box;
use super::*;

pub(super) fn draw_joints(
    path: &Path,
    plan: &Plan,
    record: &Record,
    speed_limits: &[f64],
) -> anyhow::Result<()> {
    let n = record.q[0].len();
    let shown = shown_joints(n);
    let root = BitMapBackend::new(path, (960, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let areas = root.split_evenly((3, 1));
    let t_end = *record.t.last().unwrap_or(&1.0);
    let step = (record.t.len() / 2000).max(1);
    let times: Vec<f64> = record.t.iter().step_by(step).copied().collect();
    let planned = planned_joints(plan, &times, n);
    let panels: [(&str, &Vec<Vec<f64>>); 3] = [
        ("joint angle θ_i (rad)", &record.q),
        ("joint velocity θ̇_i (rad/s)", &record.qd),
        ("joint acceleration θ̈_i (rad/s²)", &record.qdd),
    ];
    for (k, (area, (label, data))) in areas.iter().zip(panels).enumerate() {
        let panel = Panel {
            k,
            label,
            data,
            planned: &planned[k],
            times: &times,
            shown: &shown,
            step,
            t_end,
        };
        draw_panel(area, &panel, plan, record, speed_limits)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// The joints drawn: all of them, or [`MAX_PLOTTED_JOINTS`] spread from the first to the last.
fn shown_joints(n: usize) -> Vec<usize> {
    if n <= MAX_PLOTTED_JOINTS {
        (0..n).collect()
    } else {
        (0..MAX_PLOTTED_JOINTS)
            .map(|i| i * (n - 1) / (MAX_PLOTTED_JOINTS - 1))
            .collect()
    }
}

/// The plan's own joint angles, rates and accelerations at `times` (joints
/// are affine in the shape parameters, so rates and accelerations map the
/// same way).
fn planned_joints(plan: &Plan, times: &[f64], n: usize) -> [Vec<Vec<f64>>; 3] {
    let mut planned = [Vec::new(), Vec::new(), Vec::new()];
    for &t in times {
        let mut rows = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        if let Ok(s) = plan.sample(t) {
            let _ = Plan::joints_into(&s, &mut rows[0]);
            let _ = s.structure.joint_rates_into(&s.rates, &mut rows[1]);
            let _ = s.structure.joint_rates_into(&s.accelerations, &mut rows[2]);
        }
        for (p, r) in planned.iter_mut().zip(rows) {
            p.push(r);
        }
    }
    planned
}

/// One panel of the joints figure: angles (`k` 0), velocities (1) or accelerations (2).
struct Panel<'a> {
    k: usize,
    label: &'a str,
    /// The measured rows, one per recorded cycle.
    data: &'a [Vec<f64>],
    /// The planned rows at `times`.
    planned: &'a [Vec<f64>],
    times: &'a [f64],
    shown: &'a [usize],
    /// Every `step`-th recorded cycle is drawn.
    step: usize,
    t_end: f64,
}

/// The panel's value range: scaled to the plan, so that single late cycles
/// show as spikes off the chart instead of flattening the planned curves;
/// the velocity panel also shows the speed limit.
fn panel_range(panel: &Panel<'_>, speed_limits: &[f64]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for row in panel.planned {
        for &j in panel.shown {
            lo = lo.min(row[j]);
            hi = hi.max(row[j]);
        }
    }
    let spread = (hi - lo).max(1e-3);
    lo -= 0.25 * spread;
    hi += 0.25 * spread;
    if panel.k == 1 {
        let v = speed_limits.iter().copied().fold(0.0, f64::max);
        lo = lo.min(-v);
        hi = hi.max(v);
    }
    (lo, hi)
}

/// Draws one panel: stage boundaries, the speed limit, the measured and the planned joints.
fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    panel: &Panel<'_>,
    plan: &Plan,
    record: &Record,
    speed_limits: &[f64],
) -> anyhow::Result<()> {
    let (k, t_end) = (panel.k, panel.t_end);
    let (lo, hi) = panel_range(panel, speed_limits);
    let pad = 0.05 * (hi - lo).max(1e-6);
    let mut chart = ChartBuilder::on(area)
        .margin(8)
        .caption(
            if k == 0 {
                "measured (colour) and planned (black, dashed); grey lines are stage boundaries"
            } else {
                ""
            },
            ("sans-serif", 13),
        )
        .x_label_area_size(28)
        .y_label_area_size(56)
        .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(panel.label)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(WHITE)
        .draw()
        .map_err(err)?;
    for s in plan.stages.iter().skip(1) {
        chart
            .draw_series(LineSeries::new(
                [(s.start_s, lo - pad), (s.start_s, hi + pad)],
                RGBColor(200, 200, 200),
            ))
            .map_err(err)?;
    }
    if k == 1 {
        let v = speed_limits.iter().copied().fold(0.0, f64::max);
        for sign in [-1.0, 1.0] {
            chart
                .draw_series(LineSeries::new(
                    [(0.0, sign * v), (t_end, sign * v)],
                    RED.stroke_width(1),
                ))
                .map_err(err)?;
        }
    }
    for (c, &j) in panel.shown.iter().enumerate() {
        let color = Palette99::pick(c).to_rgba();
        chart
            .draw_series(LineSeries::new(
                record
                    .t
                    .iter()
                    .zip(panel.data.iter())
                    .step_by(panel.step)
                    .map(|(t, row)| (*t, row[j])),
                color.stroke_width(1),
            ))
            .map_err(err)?
            .label(format!("θ{}", j + 1))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 14, y)], color));
    }
    for (c, &j) in panel.shown.iter().enumerate() {
        let series = chart
            .draw_series(DashedLineSeries::new(
                panel
                    .times
                    .iter()
                    .zip(panel.planned)
                    .map(|(t, row)| (*t, row[j])),
                3,
                3,
                BLACK.stroke_width(1),
            ))
            .map_err(err)?;
        if c == 0 {
            series
                .label("planned")
                .legend(|(x, y)| PathElement::new([(x, y), (x + 14, y)], BLACK));
        }
    }
    if k == 0 {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 11))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

pub(super) fn draw_tip(path: &Path, plan: &Plan, record: &Record) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1100, 460)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let (left, right) = root.split_horizontally(560);
    let bounds = world_box(plan, record, 560, 420);
    let step = (record.t.len() / 4000).max(1);
    let planned: Vec<(f64, f64)> = record
        .t
        .iter()
        .step_by(step)
        .filter_map(|t| plan.sample(*t).ok())
        .map(|s| (s.position.x, s.position.y))
        .collect();
    let actual: Vec<(f64, f64)> = record
        .tip
        .iter()
        .step_by(step)
        .map(|p| (p[0], p[1]))
        .collect();
    let (x0, x1, y0, y1) = bounds;
    let mut chart = ChartBuilder::on(&left)
        .caption(
            "tip path: actual (orange) and planned (black, dashed)",
            ("sans-serif", 15),
        )
        .margin(8)
        .x_label_area_size(26)
        .y_label_area_size(34)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(err)?;
    for o in &plan.scene.obstacles {
        chart
            .draw_series(LineSeries::new(
                o.iter().map(|p| (p.x, p.y)),
                RGBColor(40, 80, 140),
            ))
            .map_err(err)?;
    }
    chart
        .draw_series(LineSeries::new(
            actual,
            RGBColor(230, 120, 40).stroke_width(3),
        ))
        .map_err(err)?;
    chart
        .draw_series(DashedLineSeries::new(planned, 4, 4, BLACK.stroke_width(1)))
        .map_err(err)?;
    draw_inspection_points(&mut chart, plan)?;
    // Tip error against time, mm.
    let errors: Vec<(f64, f64)> = record
        .t
        .iter()
        .zip(&record.tip)
        .step_by(step)
        .filter_map(|(t, p)| {
            plan.sample(*t)
                .ok()
                .map(|s| (*t, 1e3 * (Vector2::new(p[0], p[1]) - s.position).norm()))
        })
        .collect();
    let top = errors.iter().map(|e| e.1).fold(1e-6, f64::max) * 1.05;
    let t_end = *record.t.last().unwrap_or(&1.0);
    let mut chart = ChartBuilder::on(&right)
        .caption("tip error |x − x_plan| (mm)", ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(26)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end, 0.0..top)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .label_style(("sans-serif", 11))
        .light_line_style(WHITE)
        .draw()
        .map_err(err)?;
    chart
        .draw_series(LineSeries::new(errors, BLUE))
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}
