//! The weights file a network is read from (`docs/nn-weights.md`): its
//! format, the built-in files, and why a file is refused.

use serde::Deserialize;
use thiserror::Error;

/// `format` of a weights file this build reads.
pub const FORMAT: &str = "polyarm-vsrp-nn/1";

/// The built-in networks, smallest first: (largest m trained, file).
pub(crate) const BUILT_IN: [(usize, &str); 3] = [
    (3, include_str!("../nn/vsrp-nn-n3.json")),
    (6, include_str!("../nn/vsrp-nn-n6.json")),
    (24, include_str!("../nn/vsrp-nn-n24.json")),
];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct WeightsFile {
    pub(crate) format: String,
    pub(crate) min_arc_links: usize,
    pub(crate) max_arc_links: usize,
    pub(crate) hidden: usize,
    pub(crate) activation: String,
    pub(crate) inputs: Vec<String>,
    pub(crate) outputs: Vec<String>,
    pub(crate) input_shift: Vec<f64>,
    pub(crate) input_scale: Vec<f64>,
    pub(crate) w1: Vec<Vec<f64>>,
    pub(crate) b1: Vec<f64>,
    pub(crate) w2: Vec<Vec<f64>>,
    pub(crate) b2: Vec<f64>,
    pub(crate) sha256: String,
    /// How the network was trained: for people, not read here.
    #[serde(default, rename = "training")]
    pub(crate) _training: serde::de::IgnoredAny,
}

pub(crate) const INPUTS: [&str; 3] = ["x_m/l", "y_m/l", "m"];
pub(crate) const OUTPUTS: [&str; 3] = ["alpha", "cos_theta_rm", "sin_theta_rm"];

/// Why a weights file was refused.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum NnError {
    #[error("weights file {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("weights file is not valid JSON for {FORMAT}: {reason}")]
    Parse { reason: String },
    #[error("weights file has format '{got}', this build reads '{FORMAT}'")]
    Format { got: String },
    #[error("weights file: {what}")]
    Shape { what: String },
    #[error("weights file's numbers hash to {computed}, the file says {stated}: it was changed after training")]
    Hash { stated: String, computed: String },
    #[error("no network covers an arc of {links} links (built in: up to m = {largest}); train one with tools/nn-train and set ik.nn_weights")]
    NotCovered { links: usize, largest: usize },
}
