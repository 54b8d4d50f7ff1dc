//! The paper's neural-network inverse of the arc P_m (eq 23, section III.B,
//! Fig. 5), followed by its "calculator" (eqs 6, 7, 34, 35).
//!
//! The network is the paper's: the inputs are the arc's tip (x_m, y_m) for
//! l = 1 and its link count m (eq 23), one hidden layer of tanh units, and the
//! outputs α and θ_rm. θ_rm comes out as (cos θ_rm, sin θ_rm) and is read with
//! atan2: an output cannot jump from 2π to 0 where the angle wraps. It is
//! trained offline by `tools/nn-train/train.py` (scikit-learn) on the paper's
//! grid; the weights file is documented in `docs/nn-weights.md` and carries a
//! SHA-256 of its numbers that [`Network::parse`] checks.
//!
//! Inference is a loop over the hidden units: no allocation, no scratch.

use std::path::Path;

use kinematics::{Arm, ShapeError, ShapeParams, Structure};
use nalgebra::Vector2;
use sha2::{Digest, Sha256};

use crate::calculator::{calculator, fits, Setpoint};
use crate::error::IkError;
use crate::weights::{NnError, WeightsFile, BUILT_IN, FORMAT, INPUTS, OUTPUTS};

/// A trained network: `out = W2·tanh(W1·z + b1) + b2`, `z = (in − shift)/scale`.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    min_arc_links: usize,
    max_arc_links: usize,
    hidden: usize,
    shift: [f64; 3],
    scale: [f64; 3],
    /// H × 3, row-major.
    w1: Vec<f64>,
    b1: Vec<f64>,
    /// 3 × H, row-major.
    w2: Vec<f64>,
    b2: [f64; 3],
    sha256: String,
}

/// SHA-256 of a network's numbers, as `docs/nn-weights.md` defines it.
fn digest(
    (min_m, max_m, hidden): (usize, usize, usize),
    shift: &[f64],
    scale: &[f64],
    w1: &[f64],
    b1: &[f64],
    w2: &[f64],
    b2: &[f64],
) -> String {
    let mut h = Sha256::new();
    h.update(FORMAT.as_bytes());
    for v in [min_m, max_m, hidden] {
        h.update((v as u64).to_le_bytes());
    }
    for part in [shift, scale, w1, b1, w2, b2] {
        for v in part {
            h.update(v.to_le_bytes());
        }
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

impl Network {
    /// Reads and checks a weights file's text.
    ///
    /// # Errors
    /// [`NnError`] for bad JSON, another format, wrong array sizes, a
    /// non-finite number, or a hash that does not match the numbers.
    pub fn parse(text: &str) -> Result<Self, NnError> {
        let f: WeightsFile = serde_json::from_str(text).map_err(|e| NnError::Parse {
            reason: e.to_string(),
        })?;
        if f.format != FORMAT {
            return Err(NnError::Format { got: f.format });
        }
        let bad = |what: String| Err(NnError::Shape { what });
        if f.activation != "tanh" {
            return bad(format!("activation '{}', expected 'tanh'", f.activation));
        }
        if f.inputs != INPUTS || f.outputs != OUTPUTS {
            return bad(format!(
                "inputs {:?} and outputs {:?}, expected {INPUTS:?} and {OUTPUTS:?}",
                f.inputs, f.outputs
            ));
        }
        if f.min_arc_links < 2 || f.max_arc_links < f.min_arc_links || f.hidden == 0 {
            return bad(format!(
                "arc links {}..={} and {} hidden units",
                f.min_arc_links, f.max_arc_links, f.hidden
            ));
        }
        let h = f.hidden;
        let rows_ok = |rows: &[Vec<f64>], n: usize, len: usize| {
            rows.len() == n && rows.iter().all(|r| r.len() == len)
        };
        if f.input_shift.len() != 3
            || f.input_scale.len() != 3
            || !rows_ok(&f.w1, h, 3)
            || f.b1.len() != h
            || !rows_ok(&f.w2, 3, h)
            || f.b2.len() != 3
        {
            return bad(format!(
                "array sizes do not fit 3 inputs, {h} hidden units, 3 outputs"
            ));
        }
        let w1: Vec<f64> = f.w1.concat();
        let w2: Vec<f64> = f.w2.concat();
        let all = [&f.input_shift, &f.input_scale, &w1, &f.b1, &w2, &f.b2];
        if all.iter().any(|p| p.iter().any(|v| !v.is_finite())) {
            return bad("a number is not finite".into());
        }
        if f.input_scale.contains(&0.0) {
            return bad("an input scale is 0".into());
        }
        let computed = digest(
            (f.min_arc_links, f.max_arc_links, h),
            &f.input_shift,
            &f.input_scale,
            &w1,
            &f.b1,
            &w2,
            &f.b2,
        );
        if computed != f.sha256.to_ascii_lowercase() {
            return Err(NnError::Hash {
                stated: f.sha256,
                computed,
            });
        }
        let three = |v: &[f64]| [v[0], v[1], v[2]];
        Ok(Self {
            min_arc_links: f.min_arc_links,
            max_arc_links: f.max_arc_links,
            hidden: h,
            shift: three(&f.input_shift),
            scale: three(&f.input_scale),
            w1,
            b1: f.b1,
            w2,
            b2: three(&f.b2),
            sha256: computed,
        })
    }

    /// Reads and checks a weights file.
    ///
    /// # Errors
    /// [`NnError::Read`] if it cannot be read, else as [`Network::parse`].
    pub fn load(path: &Path) -> Result<Self, NnError> {
        let text = std::fs::read_to_string(path).map_err(|e| NnError::Read {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::parse(&text)
    }

    /// The smallest built-in network trained on arcs of up to `links` links.
    ///
    /// # Errors
    /// [`NnError::NotCovered`] above the largest; a corrupt built-in file.
    pub fn built_in(links: usize) -> Result<Self, NnError> {
        let (_, text) =
            BUILT_IN
                .iter()
                .find(|(max, _)| *max >= links)
                .ok_or(NnError::NotCovered {
                    links,
                    largest: BUILT_IN[BUILT_IN.len() - 1].0,
                })?;
        Self::parse(text)
    }

    /// `path`'s network, or the built-in one for an n-link arm.
    ///
    /// # Errors
    /// As [`Network::load`] or [`Network::built_in`].
    pub fn for_arm(links: usize, path: Option<&Path>) -> Result<Self, NnError> {
        match path {
            Some(p) => Self::load(p),
            None => Self::built_in(links),
        }
    }

    /// Trained arc link counts m.
    pub fn arc_links(&self) -> (usize, usize) {
        (self.min_arc_links, self.max_arc_links)
    }

    /// Hidden units.
    pub fn hidden(&self) -> usize {
        self.hidden
    }

    /// Weights and biases: 3H + H + 3H + 3.
    pub fn parameters(&self) -> usize {
        self.w1.len() + self.b1.len() + self.w2.len() + self.b2.len()
    }

    /// The file's SHA-256, as checked.
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    /// (α, θ_rm) of the P_m whose tip is `(x, y)`, in link lengths (eq 23).
    /// θ_rm is in (−π, π]; α is what the network says, not clamped.
    pub fn infer(&self, x: f64, y: f64, arc_links: usize) -> (f64, f64) {
        let input = [x, y, arc_links as f64];
        let mut z = [0.0; 3];
        for i in 0..3 {
            z[i] = (input[i] - self.shift[i]) / self.scale[i];
        }
        let h = self.hidden;
        let mut out = self.b2;
        for j in 0..h {
            let w = &self.w1[3 * j..3 * j + 3];
            let a = (w[0] * z[0] + w[1] * z[1] + w[2] * z[2] + self.b1[j]).tanh();
            for (k, o) in out.iter_mut().enumerate() {
                *o += self.w2[k * h + j] * a;
            }
        }
        (out[0], out[2].atan2(out[1]))
    }
}

/// Relative slack on the reach test, as the exact inverse's.
const REACH_SLACK: f64 = 1e-12;

/// The network IK at one cycle: tip setpoint (+ shape hint) → q, q̇, q̈. The
/// line is subtracted exactly (eqs 39–40, it has no unknowns); the network
/// gives the arc's (α, θ_rm); the calculator gives joints (eqs 6–7) and, from
/// the tip velocity and acceleration at that shape, rates (eqs 34–35).
#[derive(Debug, Clone)]
pub struct NnIk {
    net: Network,
    link_length: f64,
    previous: Vec<f64>,
}

impl NnIk {
    /// # Errors
    /// [`NnError::NotCovered`] when the network was not trained on arcs of n links.
    pub fn new(arm: &Arm, net: Network) -> Result<Self, NnError> {
        if net.max_arc_links < arm.links() {
            return Err(NnError::NotCovered {
                links: arm.links(),
                largest: net.max_arc_links,
            });
        }
        Ok(Self {
            net,
            link_length: arm.link_length(),
            previous: vec![0.0; arm.links()],
        })
    }

    pub fn network(&self) -> &Network {
        &self.net
    }

    /// Continue from the arm's measured joints (at launch or after a swap).
    pub fn reset_to(&mut self, joints: &[f64]) {
        self.previous.copy_from_slice(joints);
    }

    /// The shape the network gives for `target` with the line along
    /// `line_angle` (bent by `bend`, see [`ShapeParams::bend`]). α is clamped to
    /// [−1, 1], the range the calculator's equations hold on.
    ///
    /// # Errors
    /// [`IkError`] for non-finite or unreachable targets and arcs the network
    /// was not trained on.
    pub fn shape(
        &self,
        structure: &Structure,
        target: Vector2<f64>,
        line_angle: f64,
        bend: f64,
    ) -> Result<ShapeParams, IkError> {
        if !(target.x.is_finite()
            && target.y.is_finite()
            && line_angle.is_finite()
            && bend.is_finite())
        {
            return Err(ShapeError::NonFinite { what: "target" }.into());
        }
        let m = structure.arc_links();
        if m < self.net.min_arc_links || m > self.net.max_arc_links {
            return Err(NnError::NotCovered {
                links: m,
                largest: self.net.max_arc_links,
            }
            .into());
        }
        // As the exact inverse: the line is known, the network sees the chord.
        let line = if structure.line_links() == 0 {
            ShapeParams::default()
        } else {
            ShapeParams::new(0.0, 0.0, line_angle).with_bend(bend)
        };
        let chord = target - structure.line_vector(self.link_length, &line);
        let reach = m as f64 * self.link_length;
        if chord.norm() > reach * (1.0 + REACH_SLACK) {
            return Err(ShapeError::OutOfReach {
                arc_links: m,
                needed: chord.norm(),
                reach,
            }
            .into());
        }
        let (alpha, theta) =
            self.net
                .infer(chord.x / self.link_length, chord.y / self.link_length, m);
        Ok(ShapeParams {
            extension: alpha.clamp(-1.0, 1.0),
            rotation: theta,
            ..line
        })
    }

    /// Writes q_ref, q̇_ref, q̈_ref. At a velocity singularity of the shape the
    /// network gave, rates are zero.
    ///
    /// # Errors
    /// As [`NnIk::shape`], or wrong buffer lengths.
    pub fn solve_into(
        &mut self,
        sp: &Setpoint,
        q: &mut [f64],
        qd: &mut [f64],
        qdd: &mut [f64],
    ) -> Result<(), IkError> {
        let s = &sp.structure;
        fits(s, q.len())?;
        let p = self.shape(s, sp.position, sp.line.line_angle, sp.line.bend)?;
        calculator(sp, self.link_length, &p, &mut self.previous, q, qd, qdd)
    }
}
