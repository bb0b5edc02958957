//! What a run's report says of a worker on another host (`%host=ADDR:PORT`, `deltaloop worker
//! --listen`): its address and the offset of its host's clock against this one's, as estimated from
//! round trips on the control channel (never measured): once at the start, and followed during the run
//! ([`ClockDriftEstimate`]: the drift, the offset at the end, the phase the remote releases moved by).

use deltaloop_channels::offset::RoundTrip;

/// The note every remote worker's entry carries: which figures need the clock offset and which do not.
pub const CLOCK_NOTE: &str = "the clock offset is estimated (NTP's four instants over the control \
     channel, the round trip with the least delay kept), never measured: the true offset lies within \
     the estimate +- its uncertainty. The sample-to-latch latency needs no offset: the I/O host samples \
     and latches on one clock. The remote worker's clock is its host's CLOCK_MONOTONIC placed on this \
     run's clock by the estimate, so its release instants are this run's to within the uncertainty \
     at the start; clock_drift_estimate says how far they moved by the end.";

/// The fraction of the period past which a moved phase of the remote releases is warned of.
pub const PHASE_WARN_FRACTION: f64 = 0.1;

/// The clock offset followed during the run: each state the listener sends every 50 ms closes a round
/// trip (NTP's four instants, symmetric mode); the least-delay round trip of each window of 8 is kept
/// (NTP's clock filter) and a Theil-Sen line fitted to them (the median of the slopes of every pair:
/// robust against a window whose best round trip was still delayed). Every figure is an estimate.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClockDriftEstimate {
    /// Round trips made during the run (the 16 at the start included).
    pub round_trips: u64,
    /// Of them, with a negative delay (not of one round trip: left out).
    pub round_trips_rejected: u64,
    /// Round trips per kept sample of the bounded record (1 until it held `RECORD_CAP`, then 2, 4, ...).
    pub record_window_round_trips: u64,
    /// Recorded samples per window of the fit (the least-delay one of each is fitted).
    pub fit_window_samples: usize,
    /// The windows fitted (one sample each).
    pub fit_points: usize,
    /// The remote host's clock's drift against this run's clock, parts per million (ns gained per s):
    /// the Theil-Sen slope.
    pub drift_ppm: f64,
    /// The drifts of every straight line that passes within every fitted sample's uncertainty (half its
    /// delay), ppm: the drift's uncertainty, a bound that holds whatever the delays if the drift was
    /// constant (on one clock it holds 0); `null` when no line passes through all (it was not).
    pub drift_bound_ppm: Option<[f64; 2]>,
    /// Sen's 95 % interval of the slope, ppm, which would hold if the windows' errors were
    /// independent. They are not (the delays' asymmetry wanders with the hosts' load): on one machine,
    /// where the drift is 0, it left 0 out in 3 of 10 runs of 10 s. Read `drift_bound_ppm`.
    pub drift_ci95_independent_ppm: [f64; 2],
    /// This run's clock at the end the figures below are taken at (when the remote worker stopped its
    /// boards), ns.
    pub end_ns: u64,
    /// The offset (remote clock minus this run's) at `end_ns` by the fitted line, ns.
    pub offset_at_end_ns: i64,
    /// The offsets at `end_ns` of every line through every fitted sample's interval, ns: the bound on the
    /// true one (as `drift_bound_ppm`); `null` with it.
    pub offset_at_end_bound_ns: Option<[i64; 2]>,
    /// Its uncertainty, ns: the farther end of `offset_at_end_bound_ns` from the estimate, and at
    /// least the median of the fitted samples' half-delays plus the most Sen's interval moves the line
    /// at `end_ns` (the only figure when there is no bound).
    pub offset_at_end_uncertainty_ns: u64,
    /// Of the fitted samples, the one farthest from the start's estimate: its offset minus
    /// `clock_offset_estimate_ns`, ns.
    pub largest_departure_from_start_ns: i64,
    /// That sample's uncertainty (half its delay), ns.
    pub largest_departure_uncertainty_ns: u64,
    /// Where the remote worker's releases fall at `end_ns` against this run's own, ns (positive: later):
    /// its clock was placed once by `clock_offset_estimate_ns`, so it releases period k when its host's
    /// clock reads that plus k Ts; `clock_offset_estimate_ns - offset_at_end_ns`.
    pub release_phase_at_end_ns: i64,
    /// The same in periods (`release_phase_at_end_ns / Ts`).
    pub release_phase_at_end_periods: f64,
    /// The bound on it, ns (`clock_offset_estimate_ns` minus `offset_at_end_bound_ns`: the start's
    /// estimate is what the remote clock was placed by, known exactly); `null` with it.
    pub release_phase_bound_ns: Option<[i64; 2]>,
    /// Its uncertainty, ns (`offset_at_end_uncertainty_ns`).
    pub release_phase_uncertainty_ns: u64,
}

/// One worker that ran on another host.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RemoteWorkerReport {
    /// Its index in the placement.
    pub worker: usize,
    /// The address of the `deltaloop worker --listen` that ran it.
    pub address: String,
    /// Its host's clock minus this run's clock, ns: an estimate, at the start (what the remote worker's
    /// clock was placed by).
    pub clock_offset_estimate_ns: i64,
    /// The estimate's uncertainty, ns (half the kept round trip's delay): the true offset is within
    /// `clock_offset_estimate_ns +- clock_offset_uncertainty_ns`.
    pub clock_offset_uncertainty_ns: u64,
    /// The kept round trip's delay, ns.
    pub round_trip_ns: u64,
    /// The round trips the estimate was taken from.
    pub round_trips: usize,
    /// Always true: the offset is estimated, not measured.
    pub clock_offset_estimated: bool,
    /// The offset followed during the run (estimates); `null` when too few round trips were made for a
    /// fit (a run shorter than about a second), with the reason in `clock_drift_estimate_none`.
    #[serde(default)]
    pub clock_drift_estimate: Option<ClockDriftEstimate>,
    /// Why `clock_drift_estimate` is null, when it is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clock_drift_estimate_none: Option<String>,
    /// The links with one end on this worker and the other on this host (`encoder->control`, ...):
    /// their hop latencies in the report's `links` are a send instant on one host's clock and a
    /// receive instant on the other's, so they hold the offset's error (within its uncertainty): an
    /// estimate, not a measurement.
    #[serde(default)]
    pub links_across_hosts: Vec<String>,
    /// [`CLOCK_NOTE`].
    pub note: String,
    /// The recorded round trips, on their way from the proxy to the parent (which moves them to
    /// [`RemoteWorkerReport::clock_samples`]): empty in the report.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clock_samples_sent: Vec<RoundTrip>,
    /// The recorded round trips (`run --out`'s `clock_samples.csv`), and the indices of those the fit
    /// kept; not in the JSON report.
    #[serde(skip)]
    pub clock_samples: (Vec<RoundTrip>, Vec<usize>),
    /// The indices (into `clock_samples_sent`) of the samples the fit kept, on their way (as that).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clock_samples_fitted_sent: Vec<usize>,
}

impl RemoteWorkerReport {
    /// Moves the recorded samples from the fields they travel in to [`RemoteWorkerReport::clock_samples`]
    /// (the parent does it once the record is back: the JSON report leaves them out).
    pub fn keep_samples_aside(&mut self) {
        self.clock_samples = (
            std::mem::take(&mut self.clock_samples_sent),
            std::mem::take(&mut self.clock_samples_fitted_sent),
        );
    }

    /// `run --out`'s `clock_samples.csv` of this worker's recorded round trips: the four instants
    /// (`t0_ns`, `t3_ns` on this run's clock, `t1_ns`, `t2_ns` on the remote host's), the offset
    /// estimate, its offset from the start's estimate, the delay and the uncertainty (ns), and whether
    /// the fit kept it (its window's least delay).
    pub fn samples_csv(&self) -> String {
        use std::fmt::Write as _;
        let (samples, kept) = &self.clock_samples;
        let mut s = String::from(
            "worker,t0_ns,t1_ns,t2_ns,t3_ns,offset_estimate_ns,from_start_estimate_ns,delay_ns,\
             uncertainty_ns,fitted\n",
        );
        let mut k = kept.iter().peekable();
        for (i, t) in samples.iter().enumerate() {
            let fitted = k.next_if(|&&j| j == i).is_some();
            let off = t.offset_ns();
            let d = t.delay_ns();
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{}",
                self.worker,
                t.t0_ns,
                t.t1_ns,
                t.t2_ns,
                t.t3_ns,
                off,
                i128::from(off) - i128::from(self.clock_offset_estimate_ns),
                d.map_or(String::new(), |d| d.to_string()),
                d.map_or(String::new(), |d| d.div_ceil(2).to_string()),
                u8::from(fitted)
            );
        }
        s
    }

    /// The warning a run prints when the remote releases' phase moved by more than
    /// [`PHASE_WARN_FRACTION`] of the period `ts_ns` by the end; `pipelined`: whether the run's boards
    /// were each released on their own clock (else the remote board was timed by its input, or held the
    /// plant and timed the loop itself).
    pub fn phase_warning(&self, ts_ns: u64, pipelined: bool) -> Option<String> {
        let d = self.clock_drift_estimate.as_ref()?;
        let ts = ts_ns.max(1) as f64;
        // moved for certain: the least move the bound (or the estimate +- its uncertainty) allows
        let unc = i128::from(d.release_phase_uncertainty_ns);
        let [lo, hi] = d.release_phase_bound_ns.map_or(
            [
                i128::from(d.release_phase_at_end_ns) - unc,
                i128::from(d.release_phase_at_end_ns) + unc,
            ],
            |b| [i128::from(b[0]), i128::from(b[1])],
        );
        let least = if lo > 0 {
            lo
        } else if hi < 0 {
            -hi
        } else {
            0
        };
        if least as f64 <= PHASE_WARN_FRACTION * ts {
            return None;
        }
        let within = match d.release_phase_bound_ns {
            Some([a, b]) => format!(
                "within [{:+.1}, {:+.1}] us",
                a as f64 * 1e-3,
                b as f64 * 1e-3
            ),
            None => format!("+- {:.1} us", d.release_phase_uncertainty_ns as f64 * 1e-3),
        };
        let drift = match d.drift_bound_ppm {
            Some([a, b]) => format!("{:+.2} ppm, within [{a:+.2}, {b:+.2}]", d.drift_ppm),
            None => format!("{:+.2} ppm", d.drift_ppm),
        };
        let meaning = if pipelined && !self.links_across_hosts.is_empty() {
            format!(
                "a pipelined board there is released on that clock, so its input from this host (or its \
                 output here) may not be there at its release: periods the drift alone can make miss ({})",
                self.links_across_hosts.join(", ")
            )
        } else {
            "no board of this run was released on one host's clock against another's input (chained \
             boards are timed by their input), so the loop's timing is not affected; a pipelined board \
             across these hosts would be"
                .into()
        };
        Some(format!(
            "remote worker {} at {}: its releases moved {:+.1} us ({:+.3} periods; {within}) against \
             this run's by the end (estimated clock drift {drift}): more than {:.0} % of the period \
             whatever the estimates' error; {meaning}. The remote clock is placed once at the start and \
             not corrected during the run",
            self.worker,
            self.address,
            d.release_phase_at_end_ns as f64 * 1e-3,
            d.release_phase_at_end_periods,
            PHASE_WARN_FRACTION * 100.0,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(phase_ns: i64, links: &[&str]) -> RemoteWorkerReport {
        RemoteWorkerReport {
            worker: 1,
            address: "10.0.0.2:7000".into(),
            clock_offset_estimate_ns: 1_000,
            clock_offset_uncertainty_ns: 30_000,
            round_trip_ns: 60_000,
            round_trips: 16,
            clock_offset_estimated: true,
            clock_drift_estimate: Some(ClockDriftEstimate {
                round_trips: 1_216,
                round_trips_rejected: 0,
                record_window_round_trips: 1,
                fit_window_samples: 8,
                fit_points: 152,
                drift_ppm: 37.0,
                drift_bound_ppm: Some([30.0, 44.0]),
                drift_ci95_independent_ppm: [36.0, 38.0],
                end_ns: 60_000_000_000,
                offset_at_end_ns: 1_000 - phase_ns,
                offset_at_end_bound_ns: None,
                offset_at_end_uncertainty_ns: 2_000,
                largest_departure_from_start_ns: -phase_ns,
                largest_departure_uncertainty_ns: 30_000,
                release_phase_at_end_ns: phase_ns,
                release_phase_at_end_periods: phase_ns as f64 / 1e6,
                release_phase_bound_ns: None,
                release_phase_uncertainty_ns: 2_000,
            }),
            clock_drift_estimate_none: None,
            links_across_hosts: links.iter().map(|l| l.to_string()).collect(),
            note: CLOCK_NOTE.into(),
            clock_samples_sent: vec![
                RoundTrip {
                    t0_ns: 0,
                    t1_ns: 1_010,
                    t2_ns: 1_020,
                    t3_ns: 40,
                },
                RoundTrip {
                    t0_ns: 100,
                    t1_ns: 1_150,
                    t2_ns: 1_160,
                    t3_ns: 170,
                },
            ],
            clock_samples: Default::default(),
            clock_samples_fitted_sent: vec![1],
        }
    }

    #[test]
    fn a_phase_moved_past_a_tenth_of_the_period_is_warned_of_naming_it() {
        let links = ["encoder->control", "control->dac"];
        // Ts = 1 ms: 99 us moved is under a tenth, 150 us over it; 101 us +- 2 us may be 99
        assert_eq!(report(-99_000, &links).phase_warning(1_000_000, true), None);
        assert_eq!(report(101_000, &links).phase_warning(1_000_000, true), None);
        let w = report(150_000, &links)
            .phase_warning(1_000_000, true)
            .expect("a warning");
        assert!(
            w.contains("+150.0 us") && w.contains("+0.150 periods; +- 2.0 us"),
            "{w}"
        );
        assert!(w.contains("+37.00 ppm, within [+30.00, +44.00]"), "{w}");
        assert!(w.contains("10 % of the period"), "{w}");
        // a bound is read as it is: one that reaches under a tenth is no warning
        let mut b = report(150_000, &links);
        if let Some(d) = b.clock_drift_estimate.as_mut() {
            d.release_phase_bound_ns = Some([90_000, 210_000]);
        }
        assert_eq!(b.phase_warning(1_000_000, true), None);
        if let Some(d) = b.clock_drift_estimate.as_mut() {
            d.release_phase_bound_ns = Some([-210_000, -120_000]);
            d.release_phase_at_end_ns = -150_000;
        }
        let w = b.phase_warning(1_000_000, true).expect("a warning");
        assert!(w.contains("within [-210.0, -120.0] us"), "{w}");
        assert!(w.contains("may not be there at its release") && w.contains("encoder->control"));
        // chained (or no link across): the meaning says the loop's timing is not affected
        let c = report(150_000, &[])
            .phase_warning(1_000_000, false)
            .unwrap();
        assert!(c.contains("timed by their input"), "{c}");
        // nothing fitted: nothing to warn of
        let mut none = report(150_000, &links);
        none.clock_drift_estimate = None;
        assert_eq!(none.phase_warning(1_000_000, true), None);
    }

    #[test]
    fn the_samples_travel_then_stay_out_of_the_json_and_make_the_csv() {
        let mut r = report(0, &[]);
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["clock_samples_sent"].as_array().map(Vec::len), Some(2));
        r.keep_samples_aside();
        let json = serde_json::to_value(&r).unwrap();
        assert!(json.get("clock_samples_sent").is_none(), "{json}");
        assert!(json.get("clock_samples_fitted_sent").is_none(), "{json}");
        assert!(json.get("clock_samples").is_none(), "{json}");
        let csv = r.samples_csv();
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows.len(), 3, "{csv}");
        // offset ((1010 - 0) + (1020 - 40)) / 2 = 995, 5 from the start's 1000; delay 30, 15 either way
        assert_eq!(rows[1], "1,0,1010,1020,40,995,-5,30,15,0");
        assert!(rows[2].ends_with(",1"), "{csv}");
    }
}
