//! Barrier rows from geometry: for the joint points nearest to an obstacle,
//! `nᵀ·J_j·q̇ ≥ −γ·(d − d_safe)` (a control-barrier function), with n the unit
//! normal from the obstacle to the point and J_j the point's 2×n Jacobian.

use bus::config::SafetyConfig;
use kinematics::collision::nearest_obstacle;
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
    /// (distance, normal, joint point index) of the nearest candidates, ≤ K.
    nearest: Vec<(f64, Vector2<f64>, usize)>,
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
            let Some((d, normal)) = nearest_obstacle(self.points[j], obstacles) else {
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
                self.nearest.insert(at, (d, normal, j));
            }
        }
        let l = self.arm.link_length();
        for (row, &(d, normal, j)) in self.nearest.iter().enumerate() {
            // ∂p_j/∂θ_i = Σ_{m=i}^{j−1} l·(−sin ψ_m, cos ψ_m) for i < j: first the
            // absolute angles ψ_m, then suffix sums from link j−1 down to 0.
            self.coeffs.fill(0.0);
            let mut psi = 0.0;
            for (m, &t) in q.iter().take(j).enumerate() {
                psi += t;
                self.coeffs[m] = psi;
            }
            let mut acc = Vector2::zeros();
            for m in (0..j).rev() {
                let (s, c) = self.coeffs[m].sin_cos();
                acc += l * Vector2::new(-s, c);
                self.coeffs[m] = normal.dot(&acc);
            }
            filter.set_barrier(row, &self.coeffs, -self.rate * (d - self.clearance));
        }
    }
}
