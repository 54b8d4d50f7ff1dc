//! The planar serial arm of n equal links (eqs 1–3).

use nalgebra::Vector2;
use thiserror::Error;

/// Smallest and largest link count an [`Arm`] accepts.
pub const LINKS_RANGE: std::ops::RangeInclusive<usize> = 2..=1024;

/// Why an arm description was refused.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ArmError {
    #[error("link count {links} is outside {min}..={max}")]
    LinkCount {
        links: usize,
        min: usize,
        max: usize,
    },
    #[error("link length {length} m must be finite and > 0")]
    LinkLength { length: f64 },
}

/// A planar arm of `links` equal links of `link_length` metres (symbols n and l).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    links: usize,
    link_length: f64,
}

impl Arm {
    /// # Errors
    /// [`ArmError`] when n is outside [`LINKS_RANGE`] or l is not a finite positive length.
    pub fn new(links: usize, link_length: f64) -> Result<Self, ArmError> {
        if !LINKS_RANGE.contains(&links) {
            return Err(ArmError::LinkCount {
                links,
                min: *LINKS_RANGE.start(),
                max: *LINKS_RANGE.end(),
            });
        }
        if !(link_length.is_finite() && link_length > 0.0) {
            return Err(ArmError::LinkLength {
                length: link_length,
            });
        }
        Ok(Self { links, link_length })
    }

    /// Number of links, n.
    #[inline]
    pub fn links(&self) -> usize {
        self.links
    }

    /// Link length l, in metres.
    #[inline]
    pub fn link_length(&self) -> f64 {
        self.link_length
    }

    /// Full reach n·l, in metres.
    pub fn reach(&self) -> f64 {
        self.links as f64 * self.link_length
    }

    /// Tip position from relative joint angles θ (eqs 1–2). Extra or missing
    /// entries are not read past `min(n, θ.len())`.
    pub fn tip(&self, joints: &[f64]) -> Vector2<f64> {
        let mut psi = 0.0;
        let mut tip = Vector2::zeros();
        for &theta in joints.iter().take(self.links) {
            psi += theta;
            tip += self.link_length * Vector2::new(psi.cos(), psi.sin());
        }
        tip
    }

    /// Writes the base and every joint position, n + 1 points, into `points`
    /// (cleared first; no allocation once it has capacity n + 1).
    pub fn joint_positions_into(&self, joints: &[f64], points: &mut Vec<Vector2<f64>>) {
        points.clear();
        let mut psi = 0.0;
        let mut p = Vector2::zeros();
        points.push(p);
        for &theta in joints.iter().take(self.links) {
            psi += theta;
            p += self.link_length * Vector2::new(psi.cos(), psi.sin());
            points.push(p);
        }
    }

    /// The 2×n Jacobian of eq 3, written row-wise into `dx` (∂x/∂θ_i) and `dy`
    /// (∂y/∂θ_i). O(n): column i is the suffix sum of link vectors from link i.
    pub fn jacobian_into(&self, joints: &[f64], dx: &mut [f64], dy: &mut [f64]) {
        let n = self.links.min(joints.len()).min(dx.len()).min(dy.len());
        let mut psi = 0.0;
        for i in 0..n {
            psi += joints[i];
            dx[i] = -self.link_length * psi.sin();
            dy[i] = self.link_length * psi.cos();
        }
        for i in (0..n.saturating_sub(1)).rev() {
            dx[i] += dx[i + 1];
            dy[i] += dy[i + 1];
        }
    }
}

/// Absolute link angles ψ_i = Σ_{j≤i} θ_j (eq 2), written into `psi`.
pub fn absolute_angles_into(joints: &[f64], psi: &mut [f64]) {
    let mut acc = 0.0;
    for (p, &t) in psi.iter_mut().zip(joints) {
        acc += t;
        *p = acc;
    }
}

/// `angle` shifted by a multiple of 2π to lie within π of `reference`, so that
/// angles from `atan2` stay continuous along a path.
pub fn unwrap_angle(angle: f64, reference: f64) -> f64 {
    use std::f64::consts::TAU;
    angle - TAU * ((angle - reference) / TAU).round()
}
