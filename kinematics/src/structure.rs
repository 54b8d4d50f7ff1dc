//! Two-part structures P_m L_k, L_k P_m and their mirrored forms (eqs 5, 39–40).

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

/// Which subsystem sits at the base.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Order {
    /// P_m L_k: the arc at the base, the line at the tip.
    ArcFirst,
    /// L_k P_m: the line at the base, the arc at the tip.
    LineFirst,
}

/// A structure: an arc of m ≥ 2 links and a line of k ≥ 0 links, n = m + k.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Structure {
    arc_links: usize,
    line_links: usize,
    order: Order,
    mirrored: bool,
}

/// Why a structure was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[non_exhaustive]
pub enum StructureError {
    #[error("an arc needs at least 2 links, got m = {arc_links}")]
    ArcTooShort { arc_links: usize },
    #[error("structure {structure} has {links} links but the arm has {arm_links}")]
    DoesNotFit {
        structure: String,
        links: usize,
        arm_links: usize,
    },
    #[error("cannot parse structure '{text}': expected e.g. P6, Pbar4, P3L2 or L2P3")]
    Parse { text: String },
}

impl Structure {
    /// With k = 0 the order is normalised to [`Order::ArcFirst`].
    ///
    /// # Errors
    /// [`StructureError::ArcTooShort`] when m < 2.
    pub fn new(
        arc_links: usize,
        line_links: usize,
        order: Order,
        mirrored: bool,
    ) -> Result<Self, StructureError> {
        if arc_links < 2 {
            return Err(StructureError::ArcTooShort { arc_links });
        }
        // L_0 P_m is P_m: one canonical form keeps equality and names unique.
        let order = if line_links == 0 {
            Order::ArcFirst
        } else {
            order
        };
        Ok(Self {
            arc_links,
            line_links,
            order,
            mirrored,
        })
    }

    /// The pure arc P_n (or P̄_n) of an n-link arm.
    ///
    /// # Errors
    /// [`StructureError::ArcTooShort`] when n < 2.
    pub fn arc(links: usize, mirrored: bool) -> Result<Self, StructureError> {
        Self::new(links, 0, Order::ArcFirst, mirrored)
    }

    /// m, links in the arc.
    pub fn arc_links(&self) -> usize {
        self.arc_links
    }
    /// k, links in the line.
    pub fn line_links(&self) -> usize {
        self.line_links
    }
    /// n = m + k.
    pub fn links(&self) -> usize {
        self.arc_links + self.line_links
    }
    pub fn order(&self) -> Order {
        self.order
    }
    /// True for P̄_m, the arc bulging to the right of its chord.
    pub fn mirrored(&self) -> bool {
        self.mirrored
    }

    /// # Errors
    /// [`StructureError::DoesNotFit`] when m + k differs from the arm's n.
    pub fn check_fits(&self, arm_links: usize) -> Result<(), StructureError> {
        if self.links() != arm_links {
            return Err(StructureError::DoesNotFit {
                structure: self.to_string(),
                links: self.links(),
                arm_links,
            });
        }
        Ok(())
    }

    /// Index of the first arc joint among the n joints.
    pub fn arc_start(&self) -> usize {
        match self.order {
            Order::ArcFirst => 0,
            Order::LineFirst => self.line_links,
        }
    }
}

/// Every structure of an n-link arm (eq 5): P_m L_k, L_k P_m, P̄_m L_k, L_k P̄_m
/// for m = 2..n−1 and P_n, P̄_n: `4(n − 2) + 2` for n ≥ 2 (paper-notes §8).
pub fn enumerate(links: usize) -> Vec<Structure> {
    let mut all = Vec::new();
    for m in 2..=links {
        let k = links - m;
        for mirrored in [false, true] {
            all.push(Structure {
                arc_links: m,
                line_links: k,
                order: Order::ArcFirst,
                mirrored,
            });
            if k > 0 {
                all.push(Structure {
                    arc_links: m,
                    line_links: k,
                    order: Order::LineFirst,
                    mirrored,
                });
            }
        }
    }
    all
}

impl fmt::Display for Structure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let arc = if self.mirrored { "Pbar" } else { "P" };
        match (self.order, self.line_links) {
            (_, 0) => write!(f, "{arc}{}", self.arc_links),
            (Order::ArcFirst, k) => write!(f, "{arc}{}L{k}", self.arc_links),
            (Order::LineFirst, k) => write!(f, "L{k}{arc}{}", self.arc_links),
        }
    }
}

impl FromStr for Structure {
    type Err = StructureError;

    /// Parses `P6`, `Pbar4` (also `P̄4`), `P3L2`, `L2P3`, `L2Pbar3`, case-insensitive.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = || StructureError::Parse {
            text: text.to_string(),
        };
        let lower = text.trim().to_ascii_lowercase().replace("p\u{304}", "pbar");
        // Returns (arc m, mirrored, rest) for a leading arc token.
        fn arc(s: &str) -> Option<(usize, bool, &str)> {
            let (mirrored, s) = match s.strip_prefix("pbar") {
                Some(rest) => (true, rest),
                None => (false, s.strip_prefix('p')?),
            };
            let digits = s.bytes().take_while(u8::is_ascii_digit).count();
            Some((s[..digits].parse().ok()?, mirrored, &s[digits..]))
        }
        fn line(s: &str) -> Option<(usize, &str)> {
            let s = s.strip_prefix('l')?;
            let digits = s.bytes().take_while(u8::is_ascii_digit).count();
            Some((s[..digits].parse().ok()?, &s[digits..]))
        }
        let (m, k, order, mirrored) = if let Some((m, mirrored, rest)) = arc(&lower) {
            if rest.is_empty() {
                (m, 0, Order::ArcFirst, mirrored)
            } else {
                let (k, rest) = line(rest).ok_or_else(bad)?;
                if !rest.is_empty() {
                    return Err(bad());
                }
                (m, k, Order::ArcFirst, mirrored)
            }
        } else {
            let (k, rest) = line(&lower).ok_or_else(bad)?;
            let (m, mirrored, rest) = arc(rest).ok_or_else(bad)?;
            if !rest.is_empty() {
                return Err(bad());
            }
            (m, k, Order::LineFirst, mirrored)
        };
        Structure::new(m, k, order, mirrored)
    }
}
