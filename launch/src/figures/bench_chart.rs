//! The bench's chart: latency percentiles of every run from its `.hgrm` files.

use std::path::Path;

use plotters::prelude::*;

use super::*;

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

/// One run's end-to-end latency curve on the bench's chart.
struct Curve {
    /// A floor pipeline (dashed), not the stack (solid).
    floor: bool,
    label: String,
    /// (latency µs, percentile) points.
    points: Vec<(f64, f64)>,
    /// Runs with the same key share a colour: wait strategy, lead, build.
    key: String,
}

/// The curve of run `r` from its `end_to_end.hgrm` in `dir`, if it has one with data.
fn curve_of(r: &serde_json::Value, dir: &Path) -> Option<Curve> {
    let file = r["hgrm"].as_array().and_then(|h| {
        h.iter()
            .filter_map(|f| f.as_str())
            .find(|f| f.ends_with("end_to_end.hgrm"))
    })?;
    let points = read_hgrm(&dir.join(file));
    if points.is_empty() {
        return None;
    }
    let mode = format!(
        "{} lead {}",
        r["wait"].as_str().unwrap_or("?"),
        r["lead_cycles"].as_u64().unwrap_or(0)
    );
    let build = if r["build"] == "baseline" {
        " (baseline)"
    } else {
        ""
    };
    let round = match r["round"].as_u64() {
        Some(k) if k > 1 => format!(" r{k}"),
        _ => String::new(),
    };
    let label = format!("{}{build} {mode}{round}", r["kind"].as_str().unwrap_or("?"));
    Some(Curve {
        floor: r["kind"] == "floor",
        label,
        points,
        key: format!("{mode}{build}"),
    })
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
    let curves: Vec<Curve> = runs
        .iter()
        .filter(|r| {
            r["links"] == links
                && r["rate_hz"].as_f64() == Some(rate)
                && (r["kind"] == "floor" || r["ik"] == ik)
        })
        .filter_map(|r| curve_of(r, dir))
        .collect();
    if curves.is_empty() {
        bail!("no .hgrm data");
    }
    let caption = format!(
        "end-to-end latency at {rate} Hz, n = {links}, {} IK: stack (solid), floor (dashed)",
        ik.as_str().unwrap_or("?")
    );
    draw_curves(path, &caption, &curves)
}

/// Draws `curves` on log-log axes, one colour per key, with their legend.
fn draw_curves(path: &Path, caption: &str, curves: &[Curve]) -> anyhow::Result<()> {
    let top = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(1.0, f64::max)
        * 1.5;
    let low = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.0))
        .fold(f64::INFINITY, f64::min)
        .max(0.1)
        / 1.5;
    let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, ("sans-serif", 16))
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
    for Curve {
        floor,
        label,
        points,
        key,
    } in curves
    {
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
