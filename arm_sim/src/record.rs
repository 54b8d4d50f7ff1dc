//! `joints.csv`: one row per simulated cycle, streamed through a large buffer so
//! a cycle costs a formatted write into memory and only every few thousand
//! cycles a `write(2)`. Stops (and says so) at a byte limit, so a long soak
//! cannot fill the disk.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Buffer between the cycle loop and the file.
const BUFFER_BYTES: usize = 1 << 20;

/// One cycle's values, borrowed from the clock.
pub struct Row<'a> {
    pub t: f64,
    pub joints: &'a [f64],
    pub velocities: &'a [f64],
    pub accelerations: &'a [f64],
    pub tip: [f64; 2],
    pub command: &'a [f64],
    /// Obstacle clearance, m (NaN without obstacles).
    pub clearance: f64,
    /// Distance between the nearest non-adjacent links, m (NaN when not checked).
    pub self_clearance: f64,
    /// State publication to command arrival of the command applied, ns (0 if none came back).
    pub end_to_end_ns: u64,
    /// Cycles between the applied command's state and this cycle.
    pub command_age: u64,
}

/// Streams rows to a CSV file up to a byte limit.
pub struct Recorder {
    out: BufWriter<File>,
    written: u64,
    limit: u64,
    pub rows: u64,
    pub truncated: bool,
    failed: Option<String>,
}

impl Recorder {
    /// Creates `path` and writes the header for `n` joints.
    ///
    /// # Errors
    /// The file cannot be created or written.
    pub fn create(path: &Path, n: usize, limit_bytes: u64) -> std::io::Result<Self> {
        let mut out = BufWriter::with_capacity(BUFFER_BYTES, File::create(path)?);
        let mut header = String::from("t_s");
        for prefix in ["q", "qd", "qdd"] {
            for i in 1..=n {
                header.push_str(&format!(",{prefix}{i}"));
            }
        }
        header.push_str(",tip_x,tip_y");
        for i in 1..=n {
            header.push_str(&format!(",cmd{i}"));
        }
        header.push_str(",clearance_m,self_clearance_m,end_to_end_ns,command_age\n");
        out.write_all(header.as_bytes())?;
        Ok(Self {
            out,
            written: header.len() as u64,
            limit: limit_bytes,
            rows: 0,
            truncated: false,
            failed: None,
        })
    }

    /// Appends one row; past the limit, or after a write error, it only counts.
    pub fn push(&mut self, row: &Row<'_>) {
        if self.truncated || self.failed.is_some() {
            return;
        }
        if self.written >= self.limit {
            self.truncated = true;
            return;
        }
        let mut counter = Counting {
            inner: &mut self.out,
            bytes: 0,
        };
        let result = (|| {
            write!(counter, "{:.6}", row.t)?;
            for v in row
                .joints
                .iter()
                .chain(row.velocities)
                .chain(row.accelerations)
            {
                write!(counter, ",{v:.6e}")?;
            }
            write!(counter, ",{:.6e},{:.6e}", row.tip[0], row.tip[1])?;
            for v in row.command {
                write!(counter, ",{v:.6e}")?;
            }
            writeln!(
                counter,
                ",{:.6e},{:.6e},{},{}",
                row.clearance, row.self_clearance, row.end_to_end_ns, row.command_age
            )
        })();
        self.written += counter.bytes;
        match result {
            Ok(()) => self.rows += 1,
            Err(e) => self.failed = Some(e.to_string()),
        }
    }

    /// Flushes the buffer; the first write error, if any.
    pub fn finish(mut self) -> Result<(u64, bool), String> {
        if let Some(e) = self.failed {
            return Err(e);
        }
        self.out.flush().map_err(|e| e.to_string())?;
        Ok((self.rows, self.truncated))
    }
}

struct Counting<'a, W: Write> {
    inner: &'a mut W,
    bytes: u64,
}

impl<W: Write> Write for Counting<'_, W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row<'a>(q: &'a [f64]) -> Row<'a> {
        Row {
            t: 0.001,
            joints: q,
            velocities: q,
            accelerations: q,
            tip: [1.0, 2.0],
            command: q,
            clearance: f64::NAN,
            self_clearance: 0.5,
            end_to_end_ns: 1234,
            command_age: 1,
        }
    }

    #[test]
    fn rows_have_the_header_width_and_stop_at_the_limit() {
        let dir = std::env::temp_dir().join(format!("polyarm-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("joints.csv");
        let q = [0.1, -0.2, 0.3];
        let mut r = Recorder::create(&path, 3, 2_000).unwrap();
        for _ in 0..100 {
            r.push(&row(&q));
        }
        let (rows, truncated) = r.finish().unwrap();
        assert!(truncated);
        assert!(rows > 5 && rows < 100, "{rows}");
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len() as u64, rows + 1);
        let width = lines[0].split(',').count();
        assert_eq!(width, 1 + 3 * 3 + 2 + 3 + 4);
        assert!(lines[1..].iter().all(|l| l.split(',').count() == width));
        assert!(text.len() < 2_000 + 400);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
