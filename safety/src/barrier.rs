//! Barrier rows from geometry: for the links nearest to an obstacle,
//! `nᵀ·J_c·q̇ ≥ −min(γ·(d − d_safe), s_stop(d − d_safe))` (a control-barrier
//! function; s_stop is the approach speed the joints can still brake from in
//! time, see `SafetyFilter::approach_cap`), with c the point
//! of the link nearest the obstacle, n the unit normal from the obstacle to c
//! and J_c that point's 2×n Jacobian. Links, not joints: a wall corner can
//! come between two joints that are both far from it.

use bus::config::SafetyConfig;
use kinematics::collision::nearest_obstacle_to_link;
use kinematics::Arm;
use nalgebra::Vector2;

use crate::filter::SafetyFilter;

/// Buffers for the rows, sized once.
pub struct Barriers {
    arm: Arm,
    rate: f64,
    clearance: f64,
    activation: f64,
    points: Vec<Vector2<f64>>,
    /// (distance, normal, link index j (1-based), fraction along it) of the
    /// nearest candidates, ≤ K.
    nearest: Vec<(f64, Vector2<f64>, usize, f64)>,
    coeffs: Vec<f64>,
}

impl Barriers {
    pub fn new(arm: &Arm, config: &SafetyConfig) -> Self {
        Self {
            arm: *arm,
            rate: config.barrier_rate,
            clearance: config.clearance_m,
            activation: config.activation_m,
            points: Vec::with_capacity(arm.links() + 1),
            nearest: Vec::with_capacity(config.barrier_rows + 1),
            coeffs: vec![0.0; arm.links()],
        }
    }

    /// Sets the filter's barrier rows for joints `q` (clears them first).
    pub fn fill(&mut self, q: &[f64], obstacles: &[Vec<Vector2<f64>>], filter: &mut SafetyFilter) {
        filter.clear_barriers();
        let k = filter.barrier_capacity();
        if obstacles.is_empty() || k == 0 {
            return;
        }
        self.arm.joint_positions_into(q, &mut self.points);
        self.nearest.clear();
        for j in 1..self.points.len() {
            let Some((d, fraction, normal)) =
                nearest_obstacle_to_link(self.points[j - 1], self.points[j], obstacles)
            else {
                continue;
            };
            if d >= self.activation {
                continue;
            }
            // Keep the k nearest, sorted by distance (k is small).
            let at = self.nearest.partition_point(|c| c.0 <= d);
            if at < k {
                if self.nearest.len() == k {
                    self.nearest.pop();
                }
                self.nearest.insert(at, (d, normal, j, fraction));
            }
        }
        let l = self.arm.link_length();
        for (row, &(d, normal, j, fraction)) in self.nearest.iter().enumerate() {
            link_point_row(q, l, j, fraction, normal, &mut self.coeffs);
            // Outside d_safe the approach speed is capped by γ·room and by the
            // speed the joints can still brake to rest in `room`; inside, the
            // row pushes the point out at γ·(d_safe − d).
            let room = d - self.clearance;
            let lower = if room > 0.0 {
                -(self.rate * room).min(filter.approach_cap(&self.coeffs, room))
            } else {
                -self.rate * room
            };
            filter.set_barrier(row, &self.coeffs, lower);
        }
    }
}

/// `out = nᵀ·∂c/∂θ` for the point c at `fraction` s along link `j` (1-based).
///
/// c = p_{j−1} + s·(p_j − p_{j−1}), so ∂c/∂θ_i = Σ_{m=i}^{j−1} w_m·l·(−sin ψ_m, cos ψ_m)
/// with w = s for the link itself and 1 before it: the absolute angles ψ_m
/// first, then weighted suffix sums from the link down to the base.
pub fn link_point_row(
    q: &[f64],
    link_length: f64,
    j: usize,
    fraction: f64,
    normal: Vector2<f64>,
    out: &mut [f64],
) {
    out.fill(0.0);
    let j = j.min(q.len()).min(out.len());
    let mut psi = 0.0;
    for (m, &t) in q.iter().take(j).enumerate() {
        psi += t;
        out[m] = psi;
    }
    let mut acc = Vector2::zeros();
    for m in (0..j).rev() {
        let (s, c) = out[m].sin_cos();
        let weight = if m + 1 == j { fraction } else { 1.0 };
        acc += weight * link_length * Vector2::new(-s, c);
        out[m] = normal.dot(&acc);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The row equals the finite-difference derivative of n·c(θ).
    #[test]
    fn row_is_the_jacobian_of_the_link_point() {
        let arm = Arm::new(5, 0.7).unwrap();
        let q = [0.3, -0.5, 0.8, 0.2, -1.1];
        let normal = Vector2::new(0.6, -0.8);
        let mut points = Vec::new();
        let point = |q: &[f64], j: usize, s: f64, points: &mut Vec<Vector2<f64>>| {
            arm.joint_positions_into(q, points);
            points[j - 1] + (points[j] - points[j - 1]) * s
        };
        for j in 1..=5 {
            for s in [0.0, 0.35, 1.0] {
                let mut row = [0.0; 5];
                link_point_row(&q, 0.7, j, s, normal, &mut row);
                for i in 0..5 {
                    let h = 1e-6;
                    let (mut up, mut down) = (q, q);
                    up[i] += h;
                    down[i] -= h;
                    let fd = normal
                        .dot(&(point(&up, j, s, &mut points) - point(&down, j, s, &mut points)))
                        / (2.0 * h);
                    assert!(
                        (row[i] - fd).abs() < 1e-8,
                        "j {j} s {s} i {i}: {} vs {fd}",
                        row[i]
                    );
                }
            }
        }
    }
}
