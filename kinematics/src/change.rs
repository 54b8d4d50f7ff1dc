//! Structure changes P_m L_k ↔ P_{m+1} L_{k−1} (section III.C, paper-notes §10)
//! and, line first, L_k P_m ↔ L_{k−1} P_{m+1}.
//!
//! Arc first: the distal end D of link m+1 and every link beyond it stay still.
//! Link m+1 turns about D by the angle β (its absolute direction); the tip of
//! P_m follows its proximal end `E = D − l·(cos β, sin β)` (eqs 41–43), solved
//! exactly by the P_m inverse. At the end the m+1 links form the P_{m+1} whose
//! chord ends at D.
//!
//! Line first, the same motion with base and tip swapped: the first k−1 links
//! and the tip T stay still; link k turns about its proximal end B, and P_m
//! spans from link k's distal end `B + l·(cos β, sin β)` to T. In both, P_m's
//! chord is `C − l·(cos β, sin β)` with C = D or C = T − B, the chord of the
//! P_{m+1} at the other end; only which end of P_{m+1} link m+1 (or k) becomes
//! differs. Progress σ ∈ [0, 1] drives β linearly, so any time profile can be
//! laid over it.

use nalgebra::Vector2;
use thiserror::Error;

use crate::arm::unwrap_angle;
use crate::polygon::{extension_from_chord, first_joint_angle};
use crate::shape::{ShapeError, ShapeParams};
use crate::structure::{Order, Structure, StructureError};

/// Why a structure change cannot be set up.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum ChangeError {
    #[error("{structure} has no line link to take into the arc")]
    NoLineLink { structure: String },
    #[error("{structure} cannot shrink: its arc would have fewer than 2 links")]
    ArcTooShort { structure: String },
    #[error("changing {structure}: link m+1 cannot turn about its distal end without carrying P_m's tip out of reach")]
    LeavesReach { structure: String },
    #[error(transparent)]
    Shape(#[from] ShapeError),
    #[error(transparent)]
    Structure(#[from] StructureError),
}

/// One sampled instant of a change: shape parameters of the *from* structure
/// (with link m+1 bent) and their first and second time derivatives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ChangeSample {
    pub params: ShapeParams,
    pub rates: ShapeParams,
    pub accelerations: ShapeParams,
}

/// The motion between P_m L_k (the `grown_from` end) and P_{m+1} L_{k−1}.
#[derive(Debug, Clone, PartialEq)]
pub struct StructureChange {
    link_length: f64,
    /// P_m L_k, whose parameters (with a bend) describe every instant.
    small: Structure,
    small_start: ShapeParams,
    /// P_m alone, whose tip follows E.
    small_arc: Structure,
    /// P_{m+1} L_{k−1} at the other end.
    large: Structure,
    large_params: ShapeParams,
    /// C: D, the distal end of link m+1 (arc first), or T − B (line first).
    pivot: Vector2<f64>,
    /// β at the P_m L_k end and at the P_{m+1} L_{k−1} end.
    start_angle: f64,
    end_angle: f64,
    /// True when running P_{m+1} L_{k−1} → P_m L_k.
    shrinking: bool,
}

impl StructureChange {
    /// P_m L_k (params `from`) → P_{m+1} L_{k−1}, or L_k P_m → L_{k−1} P_{m+1}.
    ///
    /// # Errors
    /// [`ChangeError`] for k = 0 or bad parameters.
    pub fn grow(
        link_length: f64,
        from: Structure,
        params: ShapeParams,
    ) -> Result<Self, ChangeError> {
        if from.line_links() == 0 {
            return Err(ChangeError::NoLineLink {
                structure: from.to_string(),
            });
        }
        from.check_params(&params)?;
        let params = params.with_bend(0.0);
        let m = from.arc_links();
        let chord = from.tip(link_length, &params) - from.line_vector(link_length, &params);
        let beta0 = params.line_angle;
        // P_m's chord plus link m+1 (or link k): the chord of P_{m+1}.
        let pivot = chord + link_length * Vector2::new(beta0.cos(), beta0.sin());
        let large = Structure::new(m + 1, from.line_links() - 1, from.order(), from.mirrored())?;
        let extension = extension_from_chord(m + 1, link_length, pivot.norm()).extension;
        let rotation = unwrap_angle(pivot.y.atan2(pivot.x), params.rotation);
        let sign = if from.mirrored() { -1.0 } else { 1.0 };
        // Fact 2: the last link of P_{m+1} points along θ_rm − θ1_std (arc first:
        // link m+1 ends the arc), its first along θ_rm + θ1_std (line first: link
        // k starts it). Of the two ways to turn the link, take the shorter one
        // along which P_m's chord stays within its reach.
        let end_side = match from.order() {
            Order::ArcFirst => -sign,
            Order::LineFirst => sign,
        };
        let shortest = unwrap_angle(
            rotation + end_side * first_joint_angle(m + 1, extension),
            beta0,
        );
        let other = shortest - std::f64::consts::TAU.copysign(shortest - beta0);
        let reach = m as f64 * link_length * (1.0 + 1e-12);
        let stays_in_reach = |end: f64| {
            (0..=256).all(|i| {
                let b = beta0 + (end - beta0) * i as f64 / 256.0;
                (pivot - link_length * Vector2::new(b.cos(), b.sin())).norm() <= reach
            })
        };
        let end_angle = if stays_in_reach(shortest) {
            shortest
        } else if stays_in_reach(other) {
            other
        } else {
            return Err(ChangeError::LeavesReach {
                structure: from.to_string(),
            });
        };
        Ok(Self {
            link_length,
            small: from,
            small_arc: Structure::arc(m, from.mirrored())?,
            small_start: params,
            large,
            large_params: ShapeParams::new(extension, rotation, params.line_angle),
            pivot,
            start_angle: beta0,
            end_angle,
            shrinking: false,
        })
    }

    /// P_{m+1} L_{k−1} (params `from`) → P_m L_k, the new line link aligned with
    /// θ_rk (`from.line_angle`, also for k − 1 = 0, where it sets the new line's
    /// direction). A line-first `from` shrinks line first; a pure arc shrinks
    /// arc first (see [`StructureChange::shrink_to`]).
    ///
    /// # Errors
    /// [`ChangeError`] for m + 1 < 3, or when P_m's chord is out of its reach.
    pub fn shrink(
        link_length: f64,
        from: Structure,
        params: ShapeParams,
    ) -> Result<Self, ChangeError> {
        Self::shrink_to(link_length, from, params, from.order())
    }

    /// [`StructureChange::shrink`] into `order`: for a pure arc P_{m+1},
    /// [`Order::LineFirst`] gives L_1 P_m (the new line link at the base). A
    /// structure that has a line keeps its own order.
    ///
    /// # Errors
    /// As [`StructureChange::shrink`].
    pub fn shrink_to(
        link_length: f64,
        from: Structure,
        params: ShapeParams,
        order: Order,
    ) -> Result<Self, ChangeError> {
        if from.arc_links() < 3 {
            return Err(ChangeError::ArcTooShort {
                structure: from.to_string(),
            });
        }
        from.check_params(&params)?;
        let order = if from.line_links() > 0 {
            from.order()
        } else {
            order
        };
        let params = params.with_bend(0.0);
        let chord = from.tip(link_length, &params) - from.line_vector(link_length, &params);
        let beta = params.line_angle;
        // P_m's chord once the new line link lies along θ_rk.
        let proximal = chord - link_length * Vector2::new(beta.cos(), beta.sin());
        let small = Structure::new(
            from.arc_links() - 1,
            from.line_links() + 1,
            order,
            from.mirrored(),
        )?;
        let arc = Structure::arc(small.arc_links(), small.mirrored())?;
        let mut start = arc.inverse(link_length, proximal, 0.0)?;
        start.rotation = unwrap_angle(start.rotation, params.rotation);
        start.line_angle = beta;
        let mut change = Self::grow(link_length, small, start)?;
        change.shrinking = true;
        Ok(change)
    }

    /// Structure at progress 0.
    pub fn from_structure(&self) -> Structure {
        if self.shrinking {
            self.large
        } else {
            self.small
        }
    }
    /// Structure at progress 1.
    pub fn to_structure(&self) -> Structure {
        if self.shrinking {
            self.small
        } else {
            self.large
        }
    }
    /// Parameters of [`Self::to_structure`] at progress 1 (no bend).
    pub fn to_params(&self) -> ShapeParams {
        if self.shrinking {
            self.small_start
        } else {
            self.large_params
        }
    }
    /// The structure whose parameters [`Self::sample`] returns: P_m L_k, bent.
    pub fn sampled_structure(&self) -> Structure {
        self.small
    }
    /// C: D, the fixed distal end of link m+1 (arc first), or T − B (line first).
    pub fn pivot(&self) -> Vector2<f64> {
        self.pivot
    }
    /// β at progress 0 and 1.
    pub fn link_angles(&self) -> (f64, f64) {
        if self.shrinking {
            (self.end_angle, self.start_angle)
        } else {
            (self.start_angle, self.end_angle)
        }
    }

    /// Shape of [`Self::sampled_structure`] at progress σ, with rates for σ̇, σ̈.
    ///
    /// # Errors
    /// [`ShapeError`] when the change moves (σ̇ or σ̈ ≠ 0) through a shape that is
    /// singular for velocity (a straight P_m, or a zero chord).
    pub fn sample(
        &self,
        progress: f64,
        progress_rate: f64,
        progress_acceleration: f64,
    ) -> Result<ChangeSample, ShapeError> {
        let (sigma, sigma_rate, sigma_acc) = if self.shrinking {
            (1.0 - progress, -progress_rate, -progress_acceleration)
        } else {
            (progress, progress_rate, progress_acceleration)
        };
        let sigma = sigma.clamp(0.0, 1.0);
        let turn = self.end_angle - self.start_angle;
        let beta = self.start_angle + turn * sigma;
        let beta_rate = turn * sigma_rate;
        let beta_acc = turn * sigma_acc;
        let l = self.link_length;
        let (sb, cb) = beta.sin_cos();
        let proximal = self.pivot - l * Vector2::new(cb, sb);
        let proximal_velocity = l * beta_rate * Vector2::new(sb, -cb);
        let proximal_acc =
            l * beta_acc * Vector2::new(sb, -cb) + l * beta_rate * beta_rate * Vector2::new(cb, sb);
        let arc = self.small_arc;
        let mut arc_params = arc.inverse(l, proximal, 0.0)?;
        arc_params.rotation = unwrap_angle(arc_params.rotation, self.small_start.rotation);
        let zero = ShapeParams::default();
        let (arc_rates, arc_accs) = arc.inverse_rates(
            l,
            &arc_params,
            proximal_velocity,
            proximal_acc,
            &zero,
            &zero,
        )?;
        let theta_rk = self.small_start.line_angle;
        Ok(ChangeSample {
            params: ShapeParams::new(arc_params.extension, arc_params.rotation, theta_rk)
                .with_bend(beta - theta_rk),
            rates: ShapeParams::new(arc_rates.extension, arc_rates.rotation, 0.0)
                .with_bend(beta_rate),
            accelerations: ShapeParams::new(arc_accs.extension, arc_accs.rotation, 0.0)
                .with_bend(beta_acc),
        })
    }
}
