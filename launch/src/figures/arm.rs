//! The arm in its scene: stage snapshots (Fig. 8 b–h) and the animated GIF.

use std::path::Path;

use nalgebra::Vector2;
use planner::Plan;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::*;

/// x and y ranges holding every obstacle, the inspection points and the arm
/// over the whole run, padded, with the aspect ratio of a `w`×`h` panel.
pub(super) fn world_box(plan: &Plan, record: &Record, w: u32, h: u32) -> (f64, f64, f64, f64) {
    let arm = plan.arm();
    let (mut x0, mut x1, mut y0, mut y1) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut grow = |p: Vector2<f64>| {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    };
    for o in &plan.scene.obstacles {
        o.iter().for_each(|p| grow(*p));
    }
    plan.scene.inspect.iter().for_each(|p| grow(*p));
    let mut points = Vec::new();
    let step = (record.t.len() / 200).max(1);
    for q in record.q.iter().step_by(step) {
        arm.joint_positions_into(q, &mut points);
        points.iter().for_each(|p| grow(*p));
    }
    let pad = 0.05 * (x1 - x0).max(y1 - y0).max(arm.link_length());
    let (mut x0, mut x1, mut y0, mut y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    let aspect = f64::from(w) / f64::from(h);
    let (dx, dy) = (x1 - x0, y1 - y0);
    if dx / dy > aspect {
        let grow = (dx / aspect - dy) / 2.0;
        y0 -= grow;
        y1 += grow;
    } else {
        let grow = (dy * aspect - dx) / 2.0;
        x0 -= grow;
        x1 += grow;
    }
    (x0, x1, y0, y1)
}

/// One picture of the arm with the obstacles, the inspection points and `trail`.
pub(super) fn draw_arm<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    plan: &Plan,
    bounds: (f64, f64, f64, f64),
    joints: &[f64],
    trail: &[[f64; 2]],
    caption: &str,
) -> anyhow::Result<()> {
    let (x0, x1, y0, y1) = bounds;
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(6)
        .x_label_area_size(22)
        .y_label_area_size(30)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(6)
        .y_labels(6)
        .label_style(("sans-serif", 11))
        .draw()
        .map_err(err)?;
    for o in &plan.scene.obstacles {
        let pts: Vec<(f64, f64)> = o.iter().map(|p| (p.x, p.y)).collect();
        let closed = o.len() > 2 && (o[0] - o[o.len() - 1]).norm() < 1e-12;
        if closed {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    pts.clone(),
                    RGBColor(170, 200, 230).filled(),
                )))
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(pts, RGBColor(40, 80, 140).stroke_width(1)))
            .map_err(err)?;
    }
    if !trail.is_empty() {
        chart
            .draw_series(LineSeries::new(
                trail.iter().map(|p| (p[0], p[1])),
                RGBColor(230, 120, 40).stroke_width(1),
            ))
            .map_err(err)?;
    }
    draw_inspection_points(&mut chart, plan)?;
    let mut points = Vec::new();
    plan.arm().joint_positions_into(joints, &mut points);
    let xy: Vec<(f64, f64)> = points.iter().map(|p| (p.x, p.y)).collect();
    chart
        .draw_series(LineSeries::new(xy.clone(), BLACK.stroke_width(3)))
        .map_err(err)?;
    let dots = if points.len() <= 65 { xy.len() } else { 1 };
    chart
        .draw_series(
            xy.iter()
                .take(dots)
                .map(|p| Circle::new(*p, 3, RGBColor(60, 60, 60).filled())),
        )
        .map_err(err)?;
    Ok(())
}

pub(super) fn draw_snapshots(path: &Path, plan: &Plan, record: &Record) -> anyhow::Result<()> {
    // t = 0, then the end of every stage: the paper's Fig. 8 (b)–(h).
    let mut times = vec![(
        0.0,
        plan.stages.first().map_or(String::new(), |_| {
            plan.sample(0.0)
                .map(|s| s.structure.to_string())
                .unwrap_or_default()
        }),
    )];
    for s in &plan.stages {
        times.push((
            s.start_s + s.duration_s,
            format!("{} → {}", s.label(), s.end_structure),
        ));
    }
    let cols = times.len().clamp(1, 4);
    let rows = times.len().div_ceil(cols);
    let (pw, ph) = (340u32, 260u32);
    let root = BitMapBackend::new(path, (pw * cols as u32, ph * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let bounds = world_box(plan, record, pw, ph - 40);
    let panels = root.split_evenly((rows, cols));
    for (i, ((t, what), area)) in times.iter().zip(panels.iter()).enumerate() {
        let row = record.row_at(*t);
        let letter = (b'a' + (i as u8 % 26)) as char;
        let caption = format!("({letter}) t = {:.1} s  {what}", record.t[row]);
        draw_arm(area, plan, bounds, &record.q[row], &[], &caption)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

pub(super) fn draw_gif(path: &Path, plan: &Plan, record: &Record) -> anyhow::Result<()> {
    let t_end = *record.t.last().unwrap_or(&0.0);
    let step_s = FRAME_STEP_S.max(t_end / MAX_FRAMES as f64);
    let frames = (t_end / step_s).floor() as usize + 1;
    let delay_ms = (step_s * 1000.0 / 2.0).round() as u32;
    let (w, h) = (480u32, 360u32);
    let root = BitMapBackend::gif(path, (w, h), delay_ms.max(20))
        .map_err(err)?
        .into_drawing_area();
    let bounds = world_box(plan, record, w, h - 30);
    for f in 0..frames {
        let t = f as f64 * step_s;
        let row = record.row_at(t);
        root.fill(&WHITE).map_err(err)?;
        let stage = plan
            .stages
            .iter()
            .rposition(|s| t >= s.start_s)
            .map(|i| format!("stage {} {}", i + 1, plan.stages[i].label()))
            .unwrap_or_default();
        let caption = format!("{}  t = {:.1} s  {stage}", plan.task, record.t[row]);
        draw_arm(
            &root,
            plan,
            bounds,
            &record.q[row],
            &record.tip[..=row],
            &caption,
        )?;
        root.present().map_err(err)?;
    }
    Ok(())
}
