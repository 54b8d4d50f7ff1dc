//! Shape parameters ↔ joint angles, and the exact inverse (eqs 6–9, 21–29, 34–35, 39–40).
//!
//! The joint angles are affine in p = (α, θ_rm, θ_rk): `θ = c + A·p`. Joint
//! velocities and accelerations are therefore `A·ṗ` and `A·p̈` exactly
//! (eqs 28–29 with paper-notes §5, eqs 34–35); one routine writes all three.

use std::f64::consts::PI;

use nalgebra::Vector2;
use thiserror::Error;

use crate::polygon::{chord_length, chord_length_derivatives, extension_from_chord};
use crate::structure::{Order, Structure};

/// Shape parameters of a structure, or their rates or accelerations.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ShapeParams {
    /// Extension coefficient α ∈ [−1, 1] (1: straight, 0: half 2m-gon, −1: closed m-gon).
    pub extension: f64,
    /// Rotation θ_rm of the arc's chord about the arc's base, rad (eq 21).
    pub rotation: f64,
    /// Absolute direction θ_rk of the line, rad (eq 40; paper-notes §9). Unused when k = 0.
    pub line_angle: f64,
    /// Bend b, rad, of the line link next to the arc against θ_rk: link m+1 of
    /// P_m L_k (or link k of L_k P_m) points along θ_rk + b. Zero except during
    /// a structure change (paper-notes §10), where that link turns about its
    /// end away from the arc.
    pub bend: f64,
}

impl ShapeParams {
    pub fn new(extension: f64, rotation: f64, line_angle: f64) -> Self {
        Self {
            extension,
            rotation,
            line_angle,
            bend: 0.0,
        }
    }
    #[must_use]
    pub fn with_bend(mut self, bend: f64) -> Self {
        self.bend = bend;
        self
    }
    fn is_finite(&self) -> bool {
        self.extension.is_finite()
            && self.rotation.is_finite()
            && self.line_angle.is_finite()
            && self.bend.is_finite()
    }
}

/// Why a shape could not be solved or mapped.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ShapeError {
    #[error("non-finite input ({what})")]
    NonFinite { what: &'static str },
    #[error("target out of reach: the arc must span {needed:.6} m but P{arc_links} reaches at most {reach:.6} m")]
    OutOfReach {
        arc_links: usize,
        needed: f64,
        reach: f64,
    },
    #[error("extension α = {extension} is outside [-1, 1]")]
    ExtensionRange { extension: f64 },
    #[error("output buffer has {got} joints, structure has {want}")]
    WrongLength { got: usize, want: usize },
    #[error("shape is singular for velocity here ({reason})")]
    Singular { reason: &'static str },
}

/// Relative slack on the reach test, so that targets computed by FK of a
/// straight arc (r = m·l up to rounding) are not refused.
const REACH_SLACK: f64 = 1e-12;

impl Structure {
    /// Joint angles θ_1..θ_n of the shape `p`, link length irrelevant.
    ///
    /// # Errors
    /// [`ShapeError::WrongLength`] if `joints.len() != n`; [`ShapeError::NonFinite`].
    pub fn joint_angles_into(&self, p: &ShapeParams, joints: &mut [f64]) -> Result<(), ShapeError> {
        self.check(p, joints.len())?;
        self.write_affine(p, true, joints);
        Ok(())
    }

    /// Joint velocities (or accelerations) from shape rates (or accelerations): `A·ṗ`.
    ///
    /// # Errors
    /// As [`Structure::joint_angles_into`].
    pub fn joint_rates_into(&self, rates: &ShapeParams, out: &mut [f64]) -> Result<(), ShapeError> {
        self.check(rates, out.len())?;
        self.write_affine(rates, false, out);
        Ok(())
    }

    fn check(&self, p: &ShapeParams, len: usize) -> Result<(), ShapeError> {
        if len != self.links() {
            return Err(ShapeError::WrongLength {
                got: len,
                want: self.links(),
            });
        }
        if !p.is_finite() {
            return Err(ShapeError::NonFinite {
                what: "shape parameters",
            });
        }
        Ok(())
    }

    /// `θ = c + A·p` with the constant c included or not.
    fn write_affine(&self, p: &ShapeParams, constant: bool, out: &mut [f64]) {
        let m = self.arc_links();
        let k = self.line_links();
        let mf = m as f64;
        let sign = if self.mirrored() { -1.0 } else { 1.0 };
        let on = if constant { 1.0 } else { 0.0 };
        // θ_1 − θ_rm = (m−1)/(2m)·(1−α)·π (eq 6); θ_i = (α−1)·π/m (eq 7).
        let first = sign * (mf - 1.0) / (2.0 * mf) * PI * (on - p.extension);
        let inner = sign * PI / mf * (p.extension - on);
        // Fact 2: the last arc link's direction is θ_rm − (θ_1 − θ_rm).
        let arc_exit = p.rotation - first;
        match self.order() {
            Order::ArcFirst => {
                out[0] = p.rotation + first;
                out[1..m].fill(inner);
                if k > 0 {
                    out[m] = p.line_angle + p.bend - arc_exit;
                    out[m + 1..].fill(0.0);
                    if k > 1 {
                        out[m + 1] = -p.bend;
                    }
                }
            }
            Order::LineFirst => {
                // Link k, the line's last, points along θ_rk + b.
                out[0] = p.line_angle;
                out[1..k].fill(0.0);
                out[k - 1] += p.bend;
                out[k] = p.rotation + first - p.line_angle - p.bend;
                out[k + 1..].fill(inner);
            }
        }
    }

    /// Tip from the closed form of eq 40: `R(θ_rm)·(r_m, 0) + k·l·(cos θ_rk, sin θ_rk)`
    /// (with the bend, link m+1 along θ_rk + b).
    pub fn tip(&self, link_length: f64, p: &ShapeParams) -> Vector2<f64> {
        let r = chord_length(self.arc_links(), link_length, p.extension);
        Vector2::new(r * p.rotation.cos(), r * p.rotation.sin()) + self.line_vector(link_length, p)
    }

    /// The line as two segments: (length, bent). The bent one is the link next
    /// to the arc (link m+1 of P_m L_k, link k of L_k P_m), which turns by the
    /// bend during a structure change; the rest is straight along θ_rk.
    fn line_segments(&self, link_length: f64) -> [(f64, bool); 2] {
        let k = self.line_links() as f64;
        match (self.order(), self.line_links()) {
            (_, 0) => [(0.0, false); 2],
            (Order::ArcFirst, _) => [(link_length, true), ((k - 1.0) * link_length, false)],
            (Order::LineFirst, _) => [((k - 1.0) * link_length, false), (link_length, true)],
        }
    }

    /// The line's vector from its start to the tip: `k·l·(cos θ_rk, sin θ_rk)` without bend.
    pub fn line_vector(&self, link_length: f64, p: &ShapeParams) -> Vector2<f64> {
        if self.line_links() == 0 {
            return Vector2::zeros();
        }
        self.line_segments(link_length)
            .iter()
            .map(|&(len, bent)| {
                let a = p.line_angle + if bent { p.bend } else { 0.0 };
                len * Vector2::new(a.cos(), a.sin())
            })
            .sum()
    }

    /// Exact inverse: the unique (α, θ_rm) that puts the tip on `target`, the line
    /// (if any) pointing along `line_angle` (paper-notes §§3, 9). θ_rm is in (−π, π];
    /// at a zero chord (closed m-gon) it is 0.
    ///
    /// # Errors
    /// [`ShapeError::NonFinite`] for NaN/∞ input, [`ShapeError::OutOfReach`] when the
    /// chord left after subtracting the line exceeds m·l.
    pub fn inverse(
        &self,
        link_length: f64,
        target: Vector2<f64>,
        line_angle: f64,
    ) -> Result<ShapeParams, ShapeError> {
        self.inverse_bent(link_length, target, line_angle, 0.0)
    }

    /// [`Structure::inverse`] with link m+1 bent by `bend` (see [`ShapeParams::bend`]).
    ///
    /// # Errors
    /// As [`Structure::inverse`].
    pub fn inverse_bent(
        &self,
        link_length: f64,
        target: Vector2<f64>,
        line_angle: f64,
        bend: f64,
    ) -> Result<ShapeParams, ShapeError> {
        if !(target.x.is_finite()
            && target.y.is_finite()
            && line_angle.is_finite()
            && bend.is_finite())
        {
            return Err(ShapeError::NonFinite { what: "target" });
        }
        let (line_angle, bend) = if self.line_links() == 0 {
            (0.0, 0.0)
        } else {
            (line_angle, bend)
        };
        let line = ShapeParams::new(0.0, 0.0, line_angle).with_bend(bend);
        let chord = target - self.line_vector(link_length, &line);
        let r = chord.norm();
        let reach = self.arc_links() as f64 * link_length;
        if r > reach * (1.0 + REACH_SLACK) {
            return Err(ShapeError::OutOfReach {
                arc_links: self.arc_links(),
                needed: r,
                reach,
            });
        }
        let extension = extension_from_chord(self.arc_links(), link_length, r).extension;
        let rotation = if r == 0.0 {
            0.0
        } else {
            chord.y.atan2(chord.x)
        };
        Ok(ShapeParams {
            extension,
            rotation,
            line_angle,
            bend,
        })
    }

    /// Shape rates and accelerations that give tip velocity `tip_velocity` and
    /// acceleration `tip_acceleration` at shape `p`, with the line's rates
    /// (θ̇_rk, ḃ) and accelerations (θ̈_rk, b̈) given in `line_rates` / `line_accelerations`
    /// (their `line_angle` and `bend` fields; the others are ignored).
    ///
    /// In polar form of the chord c = tip − line: `ṙ = ĉ·ċ`, `r·θ̇_rm = ĉ⊥·ċ`,
    /// `r̈ = ĉ·c̈ + r·θ̇_rm²`, `θ̈_rm = (ĉ⊥·c̈ − 2ṙ·θ̇_rm)/r`, and
    /// `α̇ = ṙ / r′(α)`, `α̈ = (r̈ − r″(α)·α̇²) / r′(α)`.
    ///
    /// # Errors
    /// [`ShapeError::Singular`] at a zero chord or where r′(α) vanishes (straight arc).
    pub fn inverse_rates(
        &self,
        link_length: f64,
        p: &ShapeParams,
        tip_velocity: Vector2<f64>,
        tip_acceleration: Vector2<f64>,
        line_rates: &ShapeParams,
        line_accelerations: &ShapeParams,
    ) -> Result<(ShapeParams, ShapeParams), ShapeError> {
        let finite = |v: Vector2<f64>| v.x.is_finite() && v.y.is_finite();
        if !(p.is_finite()
            && finite(tip_velocity)
            && finite(tip_acceleration)
            && line_rates.is_finite()
            && line_accelerations.is_finite())
        {
            return Err(ShapeError::NonFinite {
                what: "tip velocity or acceleration",
            });
        }
        let (mut line_rate, mut line_acc) = (
            ShapeParams::new(0.0, 0.0, line_rates.line_angle).with_bend(line_rates.bend),
            ShapeParams::new(0.0, 0.0, line_accelerations.line_angle)
                .with_bend(line_accelerations.bend),
        );
        if self.line_links() == 0 {
            line_rate = ShapeParams::default();
            line_acc = ShapeParams::default();
        }
        let mut chord_velocity = tip_velocity;
        let mut chord_acceleration = tip_acceleration;
        for &(len, bent) in &self.line_segments(link_length) {
            let (offset, offset_rate, offset_acc) = if bent {
                (p.bend, line_rate.bend, line_acc.bend)
            } else {
                (0.0, 0.0, 0.0)
            };
            let (s, c) = (p.line_angle + offset).sin_cos();
            let w = line_rate.line_angle + offset_rate;
            let dw = line_acc.line_angle + offset_acc;
            chord_velocity -= len * w * Vector2::new(-s, c);
            chord_acceleration -= len * (dw * Vector2::new(-s, c) - w * w * Vector2::new(c, s));
        }

        let (r, dr, ddr) = chord_length_derivatives(self.arc_links(), link_length, p.extension);
        if r <= 1e-9 * link_length {
            return Err(ShapeError::Singular {
                reason: "zero chord: rotation undefined",
            });
        }
        if dr.abs() <= 1e-9 * link_length {
            return Err(ShapeError::Singular {
                reason: "straight arc: chord length stationary in alpha",
            });
        }
        let (sr, cr) = p.rotation.sin_cos();
        let radial = Vector2::new(cr, sr);
        let tangential = Vector2::new(-sr, cr);
        let r_rate = radial.dot(&chord_velocity);
        let rotation_rate = tangential.dot(&chord_velocity) / r;
        let r_acc = radial.dot(&chord_acceleration) + r * rotation_rate * rotation_rate;
        let rotation_acc = (tangential.dot(&chord_acceleration) - 2.0 * r_rate * rotation_rate) / r;
        let extension_rate = r_rate / dr;
        let extension_acc = (r_acc - ddr * extension_rate * extension_rate) / dr;
        Ok((
            ShapeParams::new(extension_rate, rotation_rate, line_rate.line_angle)
                .with_bend(line_rate.bend),
            ShapeParams::new(extension_acc, rotation_acc, line_acc.line_angle)
                .with_bend(line_acc.bend),
        ))
    }

    /// Forward tip motion of a moving shape: (x, ẋ, ẍ) from p, ṗ, p̈. The inverse of
    /// [`Structure::inverse_rates`]; in polar form of the chord,
    /// `ċ = ṙ·e_r + r·θ̇_rm·e_θ`, `c̈ = (r̈ − r·θ̇_rm²)·e_r + (2ṙ·θ̇_rm + r·θ̈_rm)·e_θ`,
    /// with `ṙ = r′·α̇` and `r̈ = r″·α̇² + r′·α̈`, plus the line's rotation terms.
    pub fn tip_motion(
        &self,
        link_length: f64,
        p: &ShapeParams,
        rates: &ShapeParams,
        accelerations: &ShapeParams,
    ) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
        let (r, dr, ddr) = chord_length_derivatives(self.arc_links(), link_length, p.extension);
        let r_rate = dr * rates.extension;
        let r_acc = ddr * rates.extension * rates.extension + dr * accelerations.extension;
        let (sr, cr) = p.rotation.sin_cos();
        let radial = Vector2::new(cr, sr);
        let tangential = Vector2::new(-sr, cr);
        let w = rates.rotation;
        let mut position = r * radial;
        let mut velocity = r_rate * radial + r * w * tangential;
        let mut acceleration = (r_acc - r * w * w) * radial
            + (2.0 * r_rate * w + r * accelerations.rotation) * tangential;
        if self.line_links() > 0 {
            for &(len, bent) in &self.line_segments(link_length) {
                let (offset, offset_rate, offset_acc) = if bent {
                    (p.bend, rates.bend, accelerations.bend)
                } else {
                    (0.0, 0.0, 0.0)
                };
                let (s, c) = (p.line_angle + offset).sin_cos();
                let w = rates.line_angle + offset_rate;
                let dw = accelerations.line_angle + offset_acc;
                position += len * Vector2::new(c, s);
                velocity += len * w * Vector2::new(-s, c);
                acceleration += len * (dw * Vector2::new(-s, c) - w * w * Vector2::new(c, s));
            }
        }
        (position, velocity, acceleration)
    }

    /// Checks α ∈ [−1, 1] and finiteness.
    ///
    /// # Errors
    /// [`ShapeError::ExtensionRange`] or [`ShapeError::NonFinite`].
    pub fn check_params(&self, p: &ShapeParams) -> Result<(), ShapeError> {
        if !p.is_finite() {
            return Err(ShapeError::NonFinite {
                what: "shape parameters",
            });
        }
        if !(-1.0..=1.0).contains(&p.extension) {
            return Err(ShapeError::ExtensionRange {
                extension: p.extension,
            });
        }
        Ok(())
    }
}
