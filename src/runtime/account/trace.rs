//! The per-period trace the control stage writes: references, measured angles and commands.
//!
//! Trace data travels out of band: the control stage records it where it is produced, from the commands it
//! sends and the angles the control board keeps ([`ControlBoard::last_angles`]); only the commands cross
//! the link to the D/A board.

use deltaloop_nodes::boards::ControlBoard;

/// One row of the per-period trace, written by the control stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct TraceRow {
    /// Period the control board stepped in.
    pub period: u64,
    /// Sample instant the row's data belongs to, ns.
    pub sample_ns: u64,
    /// Reference motor angles, rad.
    pub q_ref: [f64; 3],
    /// Measured motor angles, rad.
    pub q_meas: [f64; 3],
    /// Commands, V.
    pub u_v: [f64; 3],
}

impl TraceRow {
    /// The row's exact bit pattern (period, sample instant, then the bits of `q_ref`, `q_meas`, `u_v`),
    /// for bit-for-bit comparisons of runs.
    pub fn to_bits(&self) -> [u64; 11] {
        let mut b = [0u64; 11];
        b[0] = self.period;
        b[1] = self.sample_ns;
        for j in 0..3 {
            b[2 + j] = self.q_ref[j].to_bits();
            b[5 + j] = self.q_meas[j].to_bits();
            b[8 + j] = self.u_v[j].to_bits();
        }
        b
    }
}

/// The most rows a trace holds (about 440 MB of rows), the one bound of a trace's length: a scenario
/// asking for a longer trace is refused before the run, naming it.
pub const MAX_ROWS: usize = 5_000_000;

/// A preallocated trace: rows are written without allocation until it is full, then counted as dropped.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Trace {
    /// The rows written.
    pub rows: Vec<TraceRow>,
    /// Rows that did not fit.
    pub dropped: u64,
}

impl Trace {
    /// The trace as CSV, one row per control period, motor side: `period`, `t_s`, `q_ref1_rad` ..
    /// `q_ref3_rad`, `q1_rad` .. `q3_rad`, `u1_v` .. `u3_v` (what `deltaloop run --trace` writes, and what
    /// `--plant replay:FILE` reads back, `crate::runtime::capture::replay`).
    ///
    /// # Errors
    /// The CSV writer fails (it writes to memory: only on a bug).
    pub fn to_csv(&self) -> Result<Vec<u8>, csv::Error> {
        let mut w = csv::Writer::from_writer(Vec::with_capacity(self.rows.len() * 160));
        w.write_record([
            "period",
            "t_s",
            "q_ref1_rad",
            "q_ref2_rad",
            "q_ref3_rad",
            "q1_rad",
            "q2_rad",
            "q3_rad",
            "u1_v",
            "u2_v",
            "u3_v",
        ])?;
        for r in &self.rows {
            let mut rec = vec![
                r.period.to_string(),
                format!("{:.9}", r.sample_ns as f64 * 1e-9),
            ];
            rec.extend(
                r.q_ref
                    .iter()
                    .chain(&r.q_meas)
                    .chain(&r.u_v)
                    .map(|v| format!("{v:.9e}")),
            );
            w.write_record(&rec)?;
        }
        w.into_inner().map_err(|e| e.into_error().into())
    }

    /// A trace with room for `rows` rows, at most [`MAX_ROWS`] (later rows are counted as dropped). Every
    /// page of it is written here, before the run: the control stage's first pass through the rows then
    /// takes no page fault (an unhardened run, with no `mlockall`, would take one every 4 KiB otherwise).
    pub fn with_capacity(rows: usize) -> Trace {
        let mut v = Vec::with_capacity(rows.min(MAX_ROWS));
        // up to the capacity it has (never more: no reallocation), then emptied (the pages stay)
        v.resize(v.capacity(), TraceRow::default());
        v.clear();
        Trace {
            rows: v,
            dropped: 0,
        }
    }

    #[inline]
    fn push(&mut self, row: TraceRow) {
        if self.rows.len() < self.rows.capacity() {
            self.rows.push(row);
        } else {
            self.dropped += 1;
        }
    }

    /// Records the commands `u_v` (V) the control board just produced and the angles it computed them from.
    #[inline]
    pub fn record(&mut self, period: u64, sample_ns: u64, board: &ControlBoard, u_v: [f64; 3]) {
        let (q_ref, q_meas) = board.last_angles();
        self.push(TraceRow {
            period,
            sample_ns,
            q_ref,
            q_meas,
            u_v,
        });
    }
}
