//! Figures of a run, drawn after the processes have ended from `joints.csv`
//! and the plan: stage snapshots (the paper's Fig. 8 b–h), joint angles,
//! velocities and accelerations (Figs. 6–7), the tip path against the plan,
//! and an animated GIF. Pure-Rust plotters with the embedded DejaVu Sans.

use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{anyhow, bail, Context};
use nalgebra::Vector2;
use planner::Plan;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

/// Joints drawn in the joint plots; more would be unreadable lines.
const MAX_PLOTTED_JOINTS: usize = 12;
/// Frames in the GIF, at most.
const MAX_FRAMES: usize = 150;
/// Simulated time between GIF frames, at least; shown at twice real time.
const FRAME_STEP_S: f64 = 0.2;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../assets/fonts/DejaVuSans.ttf");
        // A font that fails to parse only loses the text, never the run.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, bytes);
    });
}

/// The recorded run, column by column.
pub struct Record {
    pub t: Vec<f64>,
    pub q: Vec<Vec<f64>>,
    pub qd: Vec<Vec<f64>>,
    pub qdd: Vec<Vec<f64>>,
    pub tip: Vec<[f64; 2]>,
}

impl Record {
    /// Reads `joints.csv` as arm_sim writes it.
    ///
    /// # Errors
    /// A missing file, a missing column, or a number that does not parse.
    pub fn read(path: &Path, links: usize) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .ok_or_else(|| anyhow!("{}: no column {name}", path.display()))
        };
        let t_col = col("t_s")?;
        let q0 = col("q1")?;
        let qd0 = col("qd1")?;
        let qdd0 = col("qdd1")?;
        let (tx, ty) = (col("tip_x")?, col("tip_y")?);
        let mut r = Record {
            t: Vec::new(),
            q: Vec::new(),
            qd: Vec::new(),
            qdd: Vec::new(),
            tip: Vec::new(),
        };
        for (i, line) in lines.enumerate() {
            let v: Vec<f64> = line
                .split(',')
                .map(|x| x.parse::<f64>())
                .collect::<Result<_, _>>()
                .map_err(|e| anyhow!("{} row {}: {e}", path.display(), i + 1))?;
            if v.len() != header.len() {
                bail!(
                    "{} row {}: {} values for {} columns",
                    path.display(),
                    i + 1,
                    v.len(),
                    header.len()
                );
            }
            r.t.push(v[t_col]);
            r.q.push(v[q0..q0 + links].to_vec());
            r.qd.push(v[qd0..qd0 + links].to_vec());
            r.qdd.push(v[qdd0..qdd0 + links].to_vec());
            r.tip.push([v[tx], v[ty]]);
        }
        if r.t.is_empty() {
            bail!("{} holds no cycle", path.display());
        }
        Ok(r)
    }

    fn row_at(&self, t: f64) -> usize {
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

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e:?}")
}

/// x and y ranges holding every obstacle, the inspection points and the arm
/// over the whole run, padded, with the aspect ratio of a `w`×`h` panel.
fn world_box(plan: &Plan, record: &Record, w: u32, h: u32) -> (f64, f64, f64, f64) {
    let arm = plan.arm();
    let (mut x0, mut x1, mut y0, mut y1) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut grow = |p: Vector2<f64>| {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    };
    for o in &plan.obstacles {
        o.iter().for_each(|p| grow(*p));
    }
    plan.inspect.iter().for_each(|p| grow(*p));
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
fn draw_arm<DB: DrawingBackend>(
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
    for o in &plan.obstacles {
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
    for p in &plan.inspect {
        chart
            .draw_series(std::iter::once(Cross::new(
                (p.x, p.y),
                5,
                RED.stroke_width(2),
            )))
            .map_err(err)?;
    }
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

fn draw_snapshots(path: &Path, plan: &Plan, record: &Record) -> anyhow::Result<()> {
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

fn draw_joints(
    path: &Path,
    plan: &Plan,
    record: &Record,
    speed_limits: &[f64],
) -> anyhow::Result<()> {
    let n = record.q[0].len();
    let shown: Vec<usize> = if n <= MAX_PLOTTED_JOINTS {
        (0..n).collect()
    } else {
        (0..MAX_PLOTTED_JOINTS)
            .map(|i| i * (n - 1) / (MAX_PLOTTED_JOINTS - 1))
            .collect()
    };
    let root = BitMapBackend::new(path, (960, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let areas = root.split_evenly((3, 1));
    let t_end = *record.t.last().unwrap_or(&1.0);
    let step = (record.t.len() / 2000).max(1);
    // The plan's own joint motion at the same instants (joints are affine in
    // the shape parameters, so rates and accelerations map the same way).
    let times: Vec<f64> = record.t.iter().step_by(step).copied().collect();
    let mut planned = [Vec::new(), Vec::new(), Vec::new()];
    for &t in &times {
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
    let panels: [(&str, &Vec<Vec<f64>>); 3] = [
        ("joint angle θ_i (rad)", &record.q),
        ("joint velocity θ̇_i (rad/s)", &record.qd),
        ("joint acceleration θ̈_i (rad/s²)", &record.qdd),
    ];
    for (k, (area, (label, data))) in areas.iter().zip(panels).enumerate() {
        // Scaled to the plan: single late cycles show as spikes off the chart
        // instead of flattening the planned curves.
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for row in &planned[k] {
            for &j in &shown {
                lo = lo.min(row[j]);
                hi = hi.max(row[j]);
            }
        }
        let spread = (hi - lo).max(1e-3);
        lo -= 0.25 * spread;
        hi += 0.25 * spread;
        if k == 1 {
            let v = speed_limits.iter().copied().fold(0.0, f64::max);
            lo = lo.min(-v);
            hi = hi.max(v);
        }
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
            .y_desc(label)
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
        for (c, &j) in shown.iter().enumerate() {
            let color = Palette99::pick(c).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    record
                        .t
                        .iter()
                        .zip(data.iter())
                        .step_by(step)
                        .map(|(t, row)| (*t, row[j])),
                    color.stroke_width(1),
                ))
                .map_err(err)?
                .label(format!("θ{}", j + 1))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 14, y)], color));
        }
        for (c, &j) in shown.iter().enumerate() {
            let series = chart
                .draw_series(DashedLineSeries::new(
                    times.iter().zip(&planned[k]).map(|(t, row)| (*t, row[j])),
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
    }
    root.present().map_err(err)?;
    Ok(())
}

fn draw_tip(path: &Path, plan: &Plan, record: &Record) -> anyhow::Result<()> {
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
    for o in &plan.obstacles {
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
    for p in &plan.inspect {
        chart
            .draw_series(std::iter::once(Cross::new(
                (p.x, p.y),
                5,
                RED.stroke_width(2),
            )))
            .map_err(err)?;
    }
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

fn draw_gif(path: &Path, plan: &Plan, record: &Record) -> anyhow::Result<()> {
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

/// (latency µs, percentile) points of a `.hgrm` file.
fn read_hgrm(path: &Path) -> Vec<(f64, f64)> {
    std::fs::read_to_string(path)
        .map(|t| {
            t.lines()
                .filter_map(|l| {
                    let v: Vec<f64> = l
                        .split_whitespace()
                        .map(str::parse::<f64>)
                        .collect::<Result<_, _>>()
                        .ok()?;
                    (v.len() == 4 && v[1] < 1.0).then(|| (v[0], v[1]))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The end-to-end latency distributions of the bench's runs on one chart:
/// latency against 1/(1 − percentile), stack solid, floor dashed, one colour
/// per wait strategy and lead; for the first rate, n and IK of the bench.
pub fn draw_percentiles(path: &Path, runs: &[serde_json::Value], dir: &Path) -> anyhow::Result<()> {
    register_font();
    let Some(first) = runs.iter().find(|r| r["kind"] == "stack") else {
        bail!("no stack run");
    };
    let (links, ik, rate) = (
        first["links"].clone(),
        first["ik"].clone(),
        first["rate_hz"].as_f64().unwrap_or(0.0),
    );
    let mut curves = Vec::new();
    for r in runs {
        let mine = r["links"] == links
            && r["rate_hz"].as_f64() == Some(rate)
            && (r["kind"] == "floor" || r["ik"] == ik);
        if !mine {
            continue;
        }
        let Some(file) = r["hgrm"].as_array().and_then(|h| {
            h.iter()
                .filter_map(|f| f.as_str())
                .find(|f| f.ends_with("end_to_end.hgrm"))
        }) else {
            continue;
        };
        let points = read_hgrm(&dir.join(file));
        if !points.is_empty() {
            let mode = format!(
                "{} lead {}",
                r["wait"].as_str().unwrap_or("?"),
                r["lead_cycles"].as_u64().unwrap_or(0)
            );
            let label = format!("{} {mode}", r["kind"].as_str().unwrap_or("?"));
            curves.push((r["kind"] == "floor", label, points, mode));
        }
    }
    if curves.is_empty() {
        bail!("no .hgrm data");
    }
    let top = curves
        .iter()
        .flat_map(|c| c.2.iter().map(|p| p.0))
        .fold(1.0, f64::max)
        * 1.5;
    let low = curves
        .iter()
        .flat_map(|c| c.2.iter().map(|p| p.0))
        .fold(f64::INFINITY, f64::min)
        .max(0.1)
        / 1.5;
    let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "end-to-end latency at {rate} Hz, n = {links}, {} IK: stack (solid), floor (dashed)",
                ik.as_str().unwrap_or("?")
            ),
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d((1.0..1e5).log_scale(), (low..top).log_scale())
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("1/(1 − percentile): 10 = p90, 100 = p99, 1000 = p99.9")
        .y_desc("latency (µs, CO-corrected)")
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    let mut keys: Vec<String> = Vec::new();
    for (floor, label, points, key) in &curves {
        let c = keys.iter().position(|k| k == key).unwrap_or_else(|| {
            keys.push(key.clone());
            keys.len() - 1
        });
        let color = Palette99::pick(c).to_rgba();
        let xy: Vec<(f64, f64)> = points
            .iter()
            .map(|(v, q)| (1.0 / (1.0 - q), v.max(low)))
            .filter(|(x, _)| *x <= 1e5)
            .collect();
        let style = color.stroke_width(2);
        if *floor {
            chart
                .draw_series(DashedLineSeries::new(xy, 6, 4, style))
                .map_err(err)?
                .label(label.clone())
                .legend(move |(x, y)| {
                    plotters::element::DashedPathElement::new(
                        [(x, y), (x + 18, y)],
                        5,
                        3,
                        color.stroke_width(2),
                    )
                });
        } else {
            chart
                .draw_series(LineSeries::new(xy, style))
                .map_err(err)?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2))
                });
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}
