//! Closed forms of the arc subsystem P_m (eqs 6–22, with paper-notes §§1–4).
//!
//! Everything is written in the half-turn variable `u = (1 − α)·π/2 ∈ [0, π]`,
//! in which the chord is `r_m / l = g(u) = sin u / sin(u/m)` (eq 26 corrected).

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::Vector2;

/// Below this u the quotient forms of g′ and g″ lose digits to cancellation,
/// and a series in u is more exact.
const SERIES_BELOW: f64 = 2e-3;

/// Half-turn variable u of extension α (α = 1 → 0, α = −1 → π).
pub fn half_turn(extension: f64) -> f64 {
    (1.0 - extension) * FRAC_PI_2
}

/// θ_1 of the standard P_m: `(m − 1)/(2m)·(1 − α)·π` (eq 6).
pub fn first_joint_angle(arc_links: usize, extension: f64) -> f64 {
    let m = arc_links as f64;
    (m - 1.0) / (2.0 * m) * (1.0 - extension) * PI
}

/// θ_i, i = 2..m, of the standard P_m: `(α − 1)·π/m` (eq 7).
pub fn inner_joint_angle(arc_links: usize, extension: f64) -> f64 {
    (extension - 1.0) * PI / arc_links as f64
}

/// ψ_i of the standard P_m: `(i − (m + 1)/2)·(α − 1)·π/m`, i = 1..m
/// (eq 12 with its sign corrected, paper-notes §2).
pub fn link_angle(arc_links: usize, extension: f64, link: usize) -> f64 {
    let m = arc_links as f64;
    (link as f64 - (m + 1.0) / 2.0) * (extension - 1.0) * PI / m
}

/// g(u) = sin u / sin(u/m), with g(0) = m.
fn chord_ratio(m: f64, u: f64) -> f64 {
    if u == 0.0 {
        m
    } else {
        u.sin() / (u / m).sin()
    }
}

/// (g, g′, g″) at u; a log-series below [`SERIES_BELOW`], where the exact forms cancel.
fn chord_ratio_derivatives(m: f64, u: f64) -> (f64, f64, f64) {
    if u < SERIES_BELOW {
        // ln g = ln m − a·u² − b·u⁴ + O(u⁶), from ln(sin x / x) = −x²/6 − x⁴/180.
        let c2 = 1.0 / (m * m);
        let a = (1.0 - c2) / 6.0;
        let b = (1.0 - c2 * c2) / 180.0;
        let g = m * (-(a * u * u) - b * u.powi(4)).exp();
        let h1 = -2.0 * a * u - 4.0 * b * u.powi(3);
        let h2 = -2.0 * a - 12.0 * b * u * u;
        return (g, g * h1, g * (h1 * h1 + h2));
    }
    let (sa, ca) = u.sin_cos();
    let (sb, cb) = (u / m).sin_cos();
    let db = cb / m;
    let ddb = -sb / (m * m);
    let g = sa / sb;
    let num = ca * sb - sa * db;
    let g1 = num / (sb * sb);
    let g2 = (-sa * sb - sa * ddb) / (sb * sb) - 2.0 * db * num / (sb * sb * sb);
    (g, g1, g2)
}

/// Chord length r_m from base to tip of P_m:
/// `r_m = l·sin((α − 1)·π/2) / sin((α − 1)·π/(2m))` (eqs 13 and 26; paper-notes §3).
pub fn chord_length(arc_links: usize, link_length: f64, extension: f64) -> f64 {
    link_length * chord_ratio(arc_links as f64, half_turn(extension))
}

/// (r_m, dr_m/dα, d²r_m/dα²): the chord and its slope and curvature in α.
/// The slope is zero at α = 1 (the straight arm is singular in α).
pub fn chord_length_derivatives(
    arc_links: usize,
    link_length: f64,
    extension: f64,
) -> (f64, f64, f64) {
    let (g, g1, g2) = chord_ratio_derivatives(arc_links as f64, half_turn(extension));
    // du/dα = −π/2.
    (
        link_length * g,
        -link_length * g1 * FRAC_PI_2,
        link_length * g2 * FRAC_PI_2 * FRAC_PI_2,
    )
}

/// Result of inverting the chord: the extension and how the iteration went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChordInverse {
    /// Extension coefficient α ∈ [−1, 1].
    pub extension: f64,
    /// Newton/bisection steps taken.
    pub iterations: u32,
}

/// α such that `chord_length(m, l, α) = r`, for 0 ≤ r ≤ m·l (paper-notes §3).
///
/// Safeguarded Newton in u on the bracket [0, π]: g is strictly decreasing
/// there, so the root is unique; a step leaving the bracket is replaced by
/// bisection. Callers validate `r` and `m`; out-of-range r is clamped here.
pub fn extension_from_chord(arc_links: usize, link_length: f64, chord: f64) -> ChordInverse {
    let m = arc_links as f64;
    let rho = chord / link_length;
    if rho >= m {
        return ChordInverse {
            extension: 1.0,
            iterations: 0,
        };
    }
    if rho <= 0.0 {
        return ChordInverse {
            extension: -1.0,
            iterations: 0,
        };
    }
    let (mut lo, mut hi) = (0.0_f64, PI);
    // Two starts, kept by residual: the series g ≈ m(1 − (1 − 1/m²)u²/6), exact
    // near α = 1, and the line g ≈ (π − u)/sin(π/m), exact near α = −1.
    let near_straight = (6.0 * (m - rho) / (m * (1.0 - 1.0 / (m * m))))
        .sqrt()
        .min(PI);
    let near_closed = (PI - rho * (PI / m).sin()).max(0.0);
    let residual = |u: f64| (chord_ratio(m, u) - rho).abs();
    let mut u = if residual(near_straight) <= residual(near_closed) {
        near_straight
    } else {
        near_closed
    };
    let mut iterations = 0;
    while iterations < 100 {
        iterations += 1;
        let (g, g1, _) = chord_ratio_derivatives(m, u);
        let f = g - rho;
        // g carries rounding of a few ulps of max(g, 1): no step can improve on that.
        if f.abs() <= 4.0 * f64::EPSILON * rho.max(1.0) {
            break;
        }
        if f > 0.0 {
            lo = u;
        } else {
            hi = u;
        }
        let mut next = u - f / g1;
        // Closed bracket: a root within an ulp of π must be reachable by Newton.
        if !(next >= lo && next <= hi) {
            next = 0.5 * (lo + hi);
        }
        let step = (next - u).abs();
        u = next;
        if step <= 4.0 * f64::EPSILON * u.max(1e-300) || hi - lo <= 4.0 * f64::EPSILON * hi {
            break;
        }
    }
    ChordInverse {
        extension: (1.0 - 2.0 * u / PI).clamp(-1.0, 1.0),
        iterations,
    }
}

/// The circle inscribed in P_m: tangent to the line of every arc link.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InscribedCircle {
    /// R_m, in metres.
    pub radius: f64,
    /// (x_om, y_om) of the standard (unrotated, unmirrored) P_m.
    pub centre: Vector2<f64>,
}

/// Inscribed circle of the standard P_m (eqs 15–20, eq 18 corrected, paper-notes §4):
/// `R_m = (l/2)·tan((m − 1 + α)·π/(2m))`,
/// `x_om = (l/2)·cos θ_1 + R_m·sin θ_1`, `y_om = (l/2)·sin θ_1 − R_m·cos θ_1`.
/// `None` at α = 1, where the arm is straight and the circle is at infinity.
pub fn inscribed_circle(
    arc_links: usize,
    link_length: f64,
    extension: f64,
) -> Option<InscribedCircle> {
    if extension >= 1.0 || !extension.is_finite() {
        return None;
    }
    let m = arc_links as f64;
    let radius = 0.5 * link_length * ((m - 1.0 + extension) * PI / (2.0 * m)).tan();
    let (s1, c1) = first_joint_angle(arc_links, extension).sin_cos();
    let centre = Vector2::new(
        0.5 * link_length * c1 + radius * s1,
        0.5 * link_length * s1 - radius * c1,
    );
    Some(InscribedCircle { radius, centre })
}

/// Bound on α̇ that keeps joint 1 under `first_joint_speed` and joints 2..m under
/// `inner_joint_speed` (rad/s), for a pure extension:
/// `α̇_max = min(2m·θ̇_1max / ((m − 1)·π), m·θ̇_imax / π)` (eqs 30–31, paper-notes §5).
pub fn max_extension_rate(arc_links: usize, first_joint_speed: f64, inner_joint_speed: f64) -> f64 {
    let m = arc_links as f64;
    let by_first = 2.0 * m * first_joint_speed / ((m - 1.0) * PI);
    let by_inner = m * inner_joint_speed / PI;
    by_first.min(by_inner)
}
