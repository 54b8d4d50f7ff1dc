//! What the safety stage turns a reference into: the filter's certified
//! command ([`FilterCycle`]), or, for the bench's floor, the reference's
//! q̇_ref copied forward ([`CopyForward`]). The stage is the same for both.

use crate::binding::Binding;
use crate::certify::Breach;
use crate::cycle::FilterCycle;
use crate::filter::Outcome;

use super::report::Report;

/// A reference `[q_ref | q̇_ref | q̈_ref]` into a joint velocity command.
pub(super) trait CommandLaw {
    /// The command for `reference` into `out`: tracking against `q_own`
    /// (the state of the reference's task cycle), every limit against the
    /// newest state (`q_arm`, `qd_arm`).
    fn command(
        &mut self,
        reference: &[f64],
        q_own: &[f64],
        q_arm: &[f64],
        qd_arm: &[f64],
        out: &mut [f64],
    ) -> Outcome;

    /// Runs the cycle to come with its answer thrown away, so that its code
    /// is in the caches when the state comes; whether it ran.
    fn rehearse(&mut self, reference: &[f64], q: &[f64], qd: &[f64], out: &mut [f64]) -> bool;

    /// The drive's brake from the arm's velocity `qd` into `out`.
    fn brake_into(&self, qd: &[f64], out: &mut [f64]);

    /// The first breach the certificate found in the last refused command.
    fn last_breach(&self) -> Option<Breach>;

    /// What the law counted, into the process's report.
    fn close_report(&self, report: &mut Report);

    /// The barrier rows that bound the last command's QP answer (none: no
    /// filter ran).
    fn binding(&self) -> Option<&Binding> {
        None
    }
}

impl CommandLaw for FilterCycle {
    fn command(
        &mut self,
        reference: &[f64],
        q_own: &[f64],
        q_arm: &[f64],
        qd_arm: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        FilterCycle::command(self, reference, q_own, q_arm, qd_arm, out)
    }

    fn rehearse(&mut self, reference: &[f64], q: &[f64], qd: &[f64], out: &mut [f64]) -> bool {
        let _ = FilterCycle::command(self, reference, q, q, qd, out);
        true
    }

    fn brake_into(&self, qd: &[f64], out: &mut [f64]) {
        self.filter.brake_into(qd, out);
    }

    fn last_breach(&self) -> Option<Breach> {
        self.last_breach
    }

    fn binding(&self) -> Option<&Binding> {
        Some(&self.binding)
    }

    fn close_report(&self, report: &mut Report) {
        report.barrier_row_cycles = self.barrier_row_cycles;
        report.fast_path_misses = self.filter.fast_path_misses();
        report.certificate = self.certifier.counts();
    }
}

/// The bench's copy-forward floor: q̇_ref, unfiltered and uncertified. Its
/// brake is the filter's. The input guard keeps it beside the floor's
/// arm_sim, whose states say the commands are not for an arm.
pub(super) struct CopyForward {
    brake: FilterCycle,
}

impl CopyForward {
    /// The floor, braking as `brake` would.
    pub(super) fn new(brake: FilterCycle) -> Self {
        Self { brake }
    }
}

impl CommandLaw for CopyForward {
    fn command(
        &mut self,
        reference: &[f64],
        _: &[f64],
        _: &[f64],
        _: &[f64],
        out: &mut [f64],
    ) -> Outcome {
        let n = out.len();
        out.copy_from_slice(&reference[n..2 * n]);
        Outcome::FastPath
    }

    /// A copy needs no warming.
    fn rehearse(&mut self, _: &[f64], _: &[f64], _: &[f64], _: &mut [f64]) -> bool {
        false
    }

    fn brake_into(&self, qd: &[f64], out: &mut [f64]) {
        self.brake.filter.brake_into(qd, out);
    }

    fn last_breach(&self) -> Option<Breach> {
        None
    }

    fn close_report(&self, report: &mut Report) {
        self.brake.close_report(report);
    }
}
