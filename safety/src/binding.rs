//! Which barrier rows bound the QP's answer, and the links they hold: what
//! a command tells observers (`CommandHeader::binding_rows` and
//! `binding_links`), so that a viewer colours the links the filter actually
//! held back, not every link near an obstacle. Nothing here shapes the
//! command.

use bus::messages::{link_bit, set_link_bit, BINDING_WORDS};

use crate::barrier::Barriers;
use crate::filter::{Outcome, SafetyFilter};

/// A row binds where its slack is at most this share of its scale
/// ([`SafetyFilter::barrier_slack`]): the exact dual and the active set meet
/// their rows to rounding, the elastic QP to about 1e-8. An unpolished
/// Clarabel answer can stop short of a weakly active row by more (its
/// interior point's μ/z); such a row is not marked.
pub const BINDING_TOLERANCE: f64 = 1e-6;

/// The rows that bound the last answer, and their links as bits.
#[derive(Debug, Clone)]
pub struct Binding {
    rows: u32,
    links: [u64; BINDING_WORDS],
}

impl Default for Binding {
    fn default() -> Self {
        Self {
            rows: 0,
            links: [0; BINDING_WORDS],
        }
    }
}

impl Binding {
    /// Barrier rows that bound.
    pub fn rows(&self) -> u32 {
        self.rows
    }

    /// Their links: link i is bit `i % 64` of word `i / 64`.
    pub fn links(&self) -> &[u64; BINDING_WORDS] {
        &self.links
    }

    /// Whether a row of link `i` (0-based) bound.
    pub fn binds(&self, i: usize) -> bool {
        link_bit(&self.links, i)
    }

    /// The rows of `filter` (built by `barriers`) that `answer` meets with
    /// equality or misses, for an answer the QP gave (`outcome`); none for
    /// the fast path (the nominal met every row as it was) or a brake. A
    /// command the certificate blends toward the brake keeps the rows of the
    /// answer it is a share of; one it refuses has none ([`crate::cycle`]).
    pub fn mark(
        &mut self,
        outcome: Outcome,
        filter: &SafetyFilter,
        barriers: &Barriers,
        answer: &[f64],
    ) {
        *self = Self::default();
        let solved = matches!(
            outcome,
            Outcome::Qp | Outcome::BoxActiveSet | Outcome::RowDual | Outcome::Relaxed
        );
        if !solved {
            return;
        }
        for row in 0..filter.barrier_capacity() {
            let Some((slack, scale)) = filter.barrier_slack(row, answer) else {
                continue;
            };
            if slack > BINDING_TOLERANCE * scale {
                continue;
            }
            let Some((link, other)) = barriers.row_links(row) else {
                continue;
            };
            self.rows += 1;
            set_link_bit(&mut self.links, link);
            if let Some(other) = other {
                set_link_bit(&mut self.links, other);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use config::StackConfig;
    use kinematics::Arm;
    use nalgebra::Vector2;

    use crate::cycle::FilterCycle;
    use crate::filter::Outcome;

    /// A straight 3-link arm along x under a segment a hair outside the
    /// rows' margin (1.25·d_safe) above its outer link, turned up at its
    /// base as fast as the acceleration window allows: the outer link's row
    /// binds, and only it (the middle link has a row too, 0.21 m from the
    /// segment, with room to spare); turned down, away from it, the QP runs
    /// (the box clips the nominal) and nothing binds; a nominal of the wrong
    /// length (a brake) clears the last answer's rows.
    #[test]
    fn a_row_that_holds_the_answer_back_marks_its_link() {
        let config = StackConfig {
            links: 3,
            link_length: 1.0,
            ..StackConfig::default()
        };
        let arm = Arm::new(3, 1.0).expect("arm");
        let y = 1.25 * config.safety.clearance_m + 5e-4;
        let segment = vec![Vector2::new(2.2, y), Vector2::new(3.2, y)];
        let mut cycle = FilterCycle::new(&config, arm, vec![segment]).expect("filter");
        let (q, qd) = ([0.0; 3], [0.0; 3]);
        let mut out = [0.0; 3];
        let vmax = config.velocity_limits()[0];
        let toward = cycle.filter_nominal(&[vmax, 0.0, 0.0], &q, &qd, &mut out);
        let solved =
            |o: Outcome| matches!(o, Outcome::RowDual | Outcome::BoxActiveSet | Outcome::Qp);
        assert!(solved(toward), "{toward:?}");
        assert_eq!(cycle.filter.barrier_rows_in_use(), 2);
        let b = &cycle.binding;
        assert_eq!(b.rows(), 1, "{toward:?}");
        assert!(b.binds(2), "{:b}", b.links()[0]);
        assert!(!b.binds(1) && !b.binds(0), "{:b}", b.links()[0]);
        assert_eq!(b.links()[1..], [0; 15]);
        let away = cycle.filter_nominal(&[-0.1 * vmax, 0.0, 0.0], &q, &qd, &mut out);
        assert!(solved(away), "{away:?}");
        assert_eq!(cycle.filter.barrier_rows_in_use(), 2);
        assert_eq!(cycle.binding.rows(), 0, "{away:?}");
        assert_eq!(cycle.binding.links()[0], 0);
        let _ = cycle.filter_nominal(&[vmax, 0.0, 0.0], &q, &qd, &mut out);
        assert!(cycle.binding.rows() >= 1);
        let bad = cycle.filter_nominal(&[vmax, 0.0], &q, &qd, &mut out);
        assert_eq!(bad, Outcome::BadInput);
        assert_eq!((cycle.binding.rows(), cycle.binding.links()[0]), (0, 0));
    }
}
