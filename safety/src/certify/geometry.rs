//! The arm's geometry along a plan: joint positions turned from the plan's
//! start, and the clearances of links to obstacles and to each other.

use nalgebra::Vector2;

use super::Certifier;

impl Certifier {
    /// Every plan starts at `joints`: keep them, and each link's direction.
    pub(super) fn set_start(&mut self, joints: &[f64]) {
        self.start_joints.copy_from_slice(joints);
        let mut psi = 0.0;
        for (j, q) in joints.iter().enumerate() {
            psi += q;
            let (s, c) = psi.sin_cos();
            self.start_psi[j] = psi;
            self.start_angle[j] = [c, s];
        }
    }

    /// The joint positions at `self.q`, as [`kinematics::Arm::joint_positions_into`]
    /// gives them, but each link's direction turned from the plan's start by
    /// Δψ_j = ψ_j − ψ_j(0) (a few hundredths of a radian a tick), with
    /// Taylor polynomials exact to rounding for |Δψ| ≤ 0.5 (the first term
    /// left out is below 2e-17) and the library's sine and cosine beyond.
    pub(super) fn points_at_q(&mut self) {
        let mut turned = 0.0;
        for j in 0..self.q.len() {
            turned += self.q[j] - self.start_joints[j];
            self.turned[j] = turned;
        }
        // Independent per link and without a branch, so it vectorises; the
        // links turned farther get the library's sine and cosine after.
        let mut far = false;
        for ((d, t), [c0, s0]) in self
            .direction
            .iter_mut()
            .zip(&self.turned)
            .zip(&self.start_angle)
        {
            let (dc, ds) = small_angle_cos_sin(*t);
            *d = [c0 * dc - s0 * ds, s0 * dc + c0 * ds];
            far |= t.abs() > 0.5;
        }
        if far {
            for j in 0..self.q.len() {
                if self.turned[j].abs() > 0.5 {
                    let (s, c) = (self.start_psi[j] + self.turned[j]).sin_cos();
                    self.direction[j] = [c, s];
                }
            }
        }
        let l = self.arm.link_length();
        self.points.clear();
        let mut p = Vector2::zeros();
        self.points.push(p);
        for [c, s] in &self.direction {
            p += l * Vector2::new(*c, *s);
            self.points.push(p);
        }
    }

    /// Clearance of link `j` at `self.points` against every segment.
    pub(super) fn link_clearance_now(&self, j: usize) -> f64 {
        let (a, b) = (self.points[j], self.points[j + 1]);
        self.segments
            .iter()
            .map(|s| kinematics::collision::segment_distance(a, b, s[0], s[1]))
            .fold(f64::INFINITY, f64::min)
    }
}

/// (cos x, sin x) for |x| ≤ 0.5, by their Taylor series to x¹⁶ and x¹⁵.
pub(super) fn small_angle_cos_sin(x: f64) -> (f64, f64) {
    let x2 = x * x;
    // 1/k! for the even and the odd k.
    const C: [f64; 9] = [
        1.0,
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 20_922_789_888_000.0,
    ];
    const S: [f64; 8] = [
        1.0,
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5_040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
    ];
    let c = C.iter().rev().fold(0.0, |acc, k| acc * x2 + k);
    let s = S.iter().rev().fold(0.0, |acc, k| acc * x2 + k) * x;
    (c, s)
}

/// Smallest distance between two links that share no joint, exact below
/// `within` (pairs that provably stay farther are skipped); ∞ for n < 3.
pub(super) fn self_clearance(points: &[Vector2<f64>], within: f64) -> f64 {
    let n = points.len().saturating_sub(1);
    let mut best = f64::INFINITY;
    for i in 0..n {
        let (a0, a1) = (points[i], points[i + 1]);
        let (mid_a, half_a) = ((a0 + a1) * 0.5, (a1 - a0).norm() * 0.5);
        for j in i + 2..n {
            let (b0, b1) = (points[j], points[j + 1]);
            let lower = ((b0 + b1) * 0.5 - mid_a).norm() - half_a - (b1 - b0).norm() * 0.5;
            if lower >= best.min(within) {
                continue;
            }
            best = best.min(kinematics::collision::segment_distance(a0, a1, b0, b1));
        }
    }
    best
}
