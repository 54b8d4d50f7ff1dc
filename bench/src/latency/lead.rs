//! `--lead`: a lead in periods (`2`) or as a time (`2ms`, what the stack's
//! `lead_ms` is), resolved per rate the way the stack rounds it.

use std::str::FromStr;

/// One value of `--lead`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lead {
    /// This many periods at every rate (0: lockstep).
    Cycles(u32),
    /// This long at every rate, rounded up to whole periods, as the stack
    /// rounds `lead_ms` ([`config::ms_to_cycles`]).
    Ms(f64),
}

impl Lead {
    /// The lead in periods of `rate_hz`.
    pub fn cycles_at(self, rate_hz: f64) -> u32 {
        match self {
            Lead::Cycles(n) => n,
            Lead::Ms(ms) => config::ms_to_cycles(ms, rate_hz),
        }
    }
}

impl FromStr for Lead {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if let Some(ms) = s.strip_suffix("ms") {
            return match ms.trim().parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => Ok(Lead::Ms(v)),
                _ => Err(format!(
                    "'{s}' is not a lead: a time is a number ≥ 0 with ms (2ms)"
                )),
            };
        }
        s.parse::<u32>()
            .map(Lead::Cycles)
            .map_err(|_| format!("'{s}' is not a lead: periods (2) or a time with ms (2ms)"))
    }
}

impl std::fmt::Display for Lead {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Lead::Cycles(n) => write!(f, "{n}"),
            Lead::Ms(ms) => write!(f, "{ms}ms"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periods_and_times_resolve_per_rate_as_the_stack_rounds() {
        assert_eq!("2".parse::<Lead>(), Ok(Lead::Cycles(2)));
        assert_eq!("2ms".parse::<Lead>(), Ok(Lead::Ms(2.0)));
        assert_eq!(Lead::Ms(2.0).cycles_at(1000.0), 2);
        assert_eq!(Lead::Ms(2.0).cycles_at(4000.0), 8);
        assert_eq!(Lead::Ms(2.0).cycles_at(10000.0), 20);
        assert_eq!(Lead::Ms(0.25).cycles_at(1000.0), 1);
        assert_eq!(Lead::Ms(0.0).cycles_at(1000.0), 0);
        assert_eq!(Lead::Cycles(3).cycles_at(10000.0), 3);
        for bad in ["", "-1", "2 s", "-2ms", "NaNms", "x"] {
            assert!(bad.parse::<Lead>().is_err(), "{bad}");
        }
    }
}
