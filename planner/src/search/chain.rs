//! The structures a start can shrink into, and whether any of them holds the
//! tip at the goal clear (checked before the search itself).

use std::f64::consts::PI;

use kinematics::{Order, Structure};
use nalgebra::Vector2;

use super::{SearchError, Searcher};

impl Searcher<'_> {
    /// The orders `s` may shrink into: a pure arc either (unless the task
    /// turns line-first changes off), a structure with a line its own.
    pub(super) fn shrink_orders(&self, s: Structure) -> &'static [Order] {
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

    /// Whether any structure of the chain from `start` holds the tip at `goal`
    /// clear (θ_rk by 1°); if none does, the search cannot succeed.
    pub(super) fn goal_poses_exist(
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
