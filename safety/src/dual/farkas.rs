//! The proof that a working set's rows cannot all hold inside the box (a
//! Farkas certificate), tried where the exact dual gives up.

use super::{BoxQp, RowDual, DIM, MAX_ACTIVE_ROWS};

impl RowDual {
    /// Farkas: μ ≥ 0 over the working set with max over the box of
    /// μᵀG·q̇ < μᵀh proves that no q̇ in the box meets every row of it. The
    /// multipliers where the dual gave up are tried, then the same with
    /// their largest ones capped (a row met only at a corner of the box
    /// drives its μ to ∞ and hides the others), then each row alone.
    pub(super) fn rows_cannot_hold(
        &self,
        qp: &BoxQp<'_>,
        dl: usize,
        size: usize,
        y: &[f64; DIM],
    ) -> bool {
        let mu = &y[dl..dl + size];
        if size == 0 || mu.iter().any(|m| !(m.is_finite() && *m >= 0.0)) {
            return false;
        }
        if self.farkas(qp, size, mu) {
            return true;
        }
        let smallest = mu
            .iter()
            .copied()
            .filter(|m| *m > 0.0)
            .fold(f64::INFINITY, f64::min);
        let mut capped = [0.0; MAX_ACTIVE_ROWS];
        for cap in [1.0, 1e3, 1e6] {
            if smallest.is_finite() {
                for i in 0..size {
                    capped[i] = mu[i].min(cap * smallest);
                }
                if self.farkas(qp, size, &capped[..size]) {
                    return true;
                }
            }
        }
        (0..size).any(|r| {
            capped[..size].fill(0.0);
            capped[r] = 1.0;
            self.farkas(qp, size, &capped[..size])
        })
    }

    /// Whether `mu` (one per working-set slot, ≥ 0) is a Farkas certificate,
    /// with a rounding margin.
    fn farkas(&self, qp: &BoxQp<'_>, size: usize, mu: &[f64]) -> bool {
        let n = self.links;
        let (mut most, mut scale) = (0.0, 0.0);
        for j in 0..n {
            let (c, c_size) = (0..size).fold((0.0, 0.0), |(c, a), i| {
                let t = mu[i] * self.g[self.active[i] * n + j];
                (c + t, a + t.abs())
            });
            most += (c * qp.lo[j]).max(c * qp.hi[j]);
            scale += c_size * qp.lo[j].abs().max(qp.hi[j].abs());
        }
        let (need, need_scale) = (0..size).fold((0.0, 0.0), |(v, a), i| {
            let t = mu[i] * self.h[self.active[i]];
            (v + t, a + t.abs())
        });
        most < need - 1e-9 * (scale + need_scale)
    }
}
