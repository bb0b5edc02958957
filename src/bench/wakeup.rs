//! `deltaloop bench wakeup`: a cyclictest-style wake-up histogram per wait mode. A thread pinned to one
//! core (at `SCHED_FIFO` if asked) waits for absolute instants `period` apart with each mode in turn
//! (spin, sleep, hybrid) and records how late it woke against each instant. The p99 of the sleep's lateness
//! is what the hybrid wait's margin must exceed; the run measures it first and gives hybrid that margin.

use deltaloop_number::short;
use serde::Serialize;

use crate::bench::MAX_RUN_S;
use crate::runtime::account::metrics::LatencyHist;
use crate::runtime::account::run_report::Percentiles;
use crate::runtime::host::harden;
use crate::runtime::time::wait::{quantile, wakeup_latencies, Wait};

/// Bucket bounds of the printed histogram, ns (cyclictest prints per-us buckets; these are decades).
pub const BUCKETS_NS: [u64; 8] = [
    100, 1_000, 10_000, 30_000, 50_000, 100_000, 1_000_000, 10_000_000,
];

/// The wait modes a run measures in turn (spin, sleep, hybrid), each for every sample.
pub const MODES: usize = 3;

/// Checks that `samples` wake-ups per mode, `period_s` apart, fit in [`MAX_RUN_S`], before the run starts.
/// A run lasts `MODES x samples x period`; each flag's own bound (10^7 samples, a 1 s period) would let it
/// last 347 days, and the run cannot be stopped halfway with a result. An hour holds 1.8e7 wake-ups per
/// mode at the default 200 us, far more than a p99.9 needs (the default 10 000 take 6 s).
///
/// # Errors
/// A longer run, naming both flags' values, the run's length and the bound.
pub fn check_run_length(samples: usize, period_s: f64) -> Result<(), WakeupError> {
    let run_s = MODES as f64 * samples as f64 * period_s;
    if run_s > MAX_RUN_S {
        return Err(WakeupError::TooLong {
            samples,
            period_s,
            run_s,
        });
    }
    Ok(())
}

/// Why `bench wakeup` cannot run or write its result.
#[derive(Debug, thiserror::Error)]
pub enum WakeupError {
    /// The run would be longer than [`MAX_RUN_S`] ([`check_run_length`]).
    #[error(
        "--samples {samples} with --period {} s is a run of {} s ({MODES} wait modes x {samples} \
         wake-ups {} s apart): it must be at most {MAX_RUN_S} s (1 h); fewer samples or a shorter period",
        short(*period_s),
        short(*run_s),
        short(*period_s)
    )]
    TooLong {
        /// `--samples`.
        samples: usize,
        /// `--period`, s.
        period_s: f64,
        /// The run's length, s.
        run_s: f64,
    },
    /// The `--cyclictest-json` file cannot be written.
    #[error(transparent)]
    Output(#[from] crate::files::OutputError),
    /// The `--cyclictest-json` document cannot be formatted.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
}

/// One mode's wake-up lateness.
#[derive(Debug, Clone, Serialize)]
pub struct WakeupMode {
    /// `spin`, `sleep` or `hybrid (margin ...)`.
    pub wait: String,
    /// Wake-ups recorded.
    pub samples: usize,
    /// Lateness of the wake-ups, ns.
    pub latency_ns: Percentiles,
    /// Counts of wake-ups late by at most each bound of [`BUCKETS_NS`], and above the last.
    pub buckets: Vec<u64>,
    /// Wake-ups by whole microseconds of lateness (cyclictest's histogram), those with a count only.
    #[serde(skip)]
    pub histogram_us: std::collections::BTreeMap<u64, u64>,
    /// The least lateness, ns.
    #[serde(skip)]
    pub min_ns: u64,
    /// The mean lateness, ns.
    #[serde(skip)]
    pub mean_ns: f64,
}

/// The benchmark's report.
#[derive(Debug, Clone, Serialize)]
pub struct WakeupReport {
    /// The core the thread ran on (null: pinning failed).
    pub core: Option<usize>,
    /// Interval between the instants, ns.
    pub period_ns: u64,
    /// What the SCHED_FIFO request did, if made.
    pub sched_fifo: Option<String>,
    /// The hybrid margin used: the sleep's p99 lateness plus 5 us (at least 10 us), ns.
    pub hybrid_margin_ns: u64,
    /// Each mode.
    pub modes: Vec<WakeupMode>,
}

fn summarise(wait: Wait, lat: &[u64]) -> WakeupMode {
    let mut h = LatencyHist::new();
    for &v in lat {
        h.record(v);
    }
    let mut buckets = vec![0u64; BUCKETS_NS.len() + 1];
    for &v in lat {
        let i = BUCKETS_NS
            .iter()
            .position(|&b| v <= b)
            .unwrap_or(BUCKETS_NS.len());
        buckets[i] += 1;
    }
    let mut histogram_us = std::collections::BTreeMap::new();
    for &v in lat {
        *histogram_us.entry(v / 1000).or_insert(0) += 1;
    }
    WakeupMode {
        wait: wait.to_string(),
        samples: lat.len(),
        latency_ns: h.summary().into(),
        buckets,
        histogram_us,
        min_ns: lat.iter().copied().min().unwrap_or(0),
        mean_ns: if lat.is_empty() {
            0.0
        } else {
            lat.iter().map(|&v| v as f64).sum::<f64>() / lat.len() as f64
        },
    }
}

/// Runs `samples` wake-ups per mode, `period_ns` apart, on `core`, at `SCHED_FIFO` `fifo` if given.
pub fn run_wakeup(
    samples: usize,
    period_ns: u64,
    core: Option<usize>,
    fifo: Option<i32>,
) -> WakeupReport {
    std::thread::scope(|s| {
        s.spawn(move || {
            let pinned =
                core.filter(|&c| core_affinity::set_for_current(core_affinity::CoreId { id: c }));
            let rt = fifo.map(harden::set_fifo_current);
            let spin = wakeup_latencies(Wait::Spin, samples, period_ns);
            let sleep = wakeup_latencies(Wait::Sleep, samples, period_ns);
            let margin_ns = quantile(&sleep, 0.99).saturating_add(5_000).max(10_000);
            let hybrid_wait = Wait::Hybrid { margin_ns };
            let hybrid = wakeup_latencies(hybrid_wait, samples, period_ns);
            WakeupReport {
                core: pinned,
                period_ns,
                sched_fifo: rt.map(|r| r.to_string()),
                hybrid_margin_ns: margin_ns,
                modes: vec![
                    summarise(Wait::Spin, &spin),
                    summarise(Wait::Sleep, &sleep),
                    summarise(hybrid_wait, &hybrid),
                ],
            }
        })
        .join()
        .expect("the wake-up probe panicked")
    })
}

impl WakeupReport {
    /// The readable table.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "wake-up lateness, {} instants {:.1} us apart per mode, core {}{}",
            self.modes.first().map_or(0, |m| m.samples),
            self.period_ns as f64 * 1e-3,
            self.core.map_or("?".into(), |c| c.to_string()),
            self.sched_fifo
                .as_ref()
                .map_or(String::new(), |f| format!(", {f}"))
        );
        let _ = writeln!(
            s,
            "{:<26} {:>9} {:>9} {:>9} {:>10}  (ns)",
            "wait", "p50", "p99", "p99.9", "max"
        );
        for m in &self.modes {
            let p = m.latency_ns;
            let _ = writeln!(
                s,
                "{:<26} {:>9} {:>9} {:>9} {:>10}",
                m.wait, p.p50, p.p99, p.p999, p.max
            );
        }
        let mut head = format!("{:<26}", "histogram (late by <=)");
        for b in BUCKETS_NS {
            let _ = write!(head, " {:>7}", format!("{}us", b as f64 * 1e-3));
        }
        let _ = writeln!(s, "{head} {:>7}", "more");
        for m in &self.modes {
            let mut line = format!("{:<26}", m.wait);
            for c in &m.buckets {
                let _ = write!(line, " {c:>7}");
            }
            let _ = writeln!(s, "{line}");
        }
        let _ = writeln!(
            s,
            "hybrid margin = sleep p99 + 5 us = {:.1} us: at a Ts below it, hybrid only spins",
            self.hybrid_margin_ns as f64 * 1e-3
        );
        s
    }
}

/// `uname(2)`'s fields, as cyclictest's `sysinfo` (`realtime`: whether /sys/kernel/realtime says 1).
fn sysinfo() -> serde_json::Value {
    // SAFETY: utsname is plain bytes; uname fills it (or fails, leaving the zeros) and reads nothing.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to a utsname this function owns.
    let ok = unsafe { libc::uname(&mut u) } == 0;
    let field = |f: &[libc::c_char]| -> String {
        let bytes: Vec<u8> = f
            .iter()
            .take_while(|&&c| c != 0)
            .map(|&c| c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    };
    let realtime = std::fs::read_to_string("/sys/kernel/realtime").is_ok_and(|s| s.trim() == "1");
    if !ok {
        return serde_json::json!({ "realtime": u8::from(realtime) });
    }
    serde_json::json!({
        "sysname": field(&u.sysname),
        "nodename": field(&u.nodename),
        "release": field(&u.release),
        "version": field(&u.version),
        "machine": field(&u.machine),
        "realtime": u8::from(realtime),
    })
}

impl WakeupReport {
    /// The report in cyclictest's JSON layout (`cyclictest --json`, rt-tests): `file_version`,
    /// `cmdline` (also as `cmdline:`, the key rt-tests writes), `rt_test_version:`, `return_code`,
    /// `sysinfo`, `num_threads`, `resolution_in_ns` (0: the histogram and `min`, `max`, `avg` are in
    /// us) and `thread`: one per wait mode measured (`"0"` spin, `"1"` sleep, `"2"` hybrid; they ran
    /// one after the other on one thread), each with `histogram` (whole us of lateness -> wake-ups,
    /// non-zero ones only, as cyclictest writes them), `cycles`, `min`, `max`, `avg`, `cpu` and `node`.
    /// A `deltaloop` object says which wait each thread is and the period.
    pub fn cyclictest_json(&self, cmdline: &str) -> serde_json::Value {
        let mut threads = serde_json::Map::new();
        for (i, m) in self.modes.iter().enumerate() {
            let hist: serde_json::Map<String, serde_json::Value> = m
                .histogram_us
                .iter()
                .map(|(us, n)| (us.to_string(), (*n).into()))
                .collect();
            threads.insert(
                i.to_string(),
                serde_json::json!({
                    "histogram": hist,
                    "cycles": m.samples,
                    "min": m.min_ns / 1000,
                    "max": m.latency_ns.max / 1000,
                    "avg": (m.mean_ns / 1000.0 * 100.0).round() / 100.0,
                    "cpu": self.core.map_or(-1, |c| c as i64),
                    "node": 0,
                }),
            );
        }
        serde_json::json!({
            "file_version": 1,
            "cmdline:": cmdline,
            "cmdline": cmdline,
            "rt_test_version:": concat!("deltaloop ", env!("CARGO_PKG_VERSION")),
            "return_code": 0,
            "sysinfo": sysinfo(),
            "num_threads": self.modes.len(),
            "resolution_in_ns": 0,
            "thread": threads,
            "deltaloop": {
                "wait": self.modes.iter().map(|m| m.wait.clone()).collect::<Vec<_>>(),
                "period_ns": self.period_ns,
                "sched_fifo": self.sched_fifo,
            },
        })
    }
}

/// `bench wakeup` with `--cyclictest-json FILE` (`path`) if given: the path checked before the run
/// (a regular file or none, not an input), [`run_wakeup`], then the file written
/// ([`WakeupReport::cyclictest_json`]).
///
/// # Errors
/// [`WakeupError::Output`]: a path that cannot be written (before the run), or the file's write.
pub fn run_with_cyclictest_json(
    path: Option<&std::path::Path>,
    samples: usize,
    period_ns: u64,
    core: Option<usize>,
    fifo: Option<i32>,
) -> Result<WakeupReport, WakeupError> {
    if let Some(p) = path {
        crate::files::check_output_paths(&[("--cyclictest-json", p.to_path_buf())], &[])?;
    }
    let r = run_wakeup(samples, period_ns, core, fifo);
    if let Some(p) = path {
        let cmdline = std::env::args().collect::<Vec<_>>().join(" ");
        let text = serde_json::to_string_pretty(&r.cyclictest_json(&cmdline))?;
        let mut out = crate::files::OutputSet::new();
        out.add(p, text.as_bytes())
            .map_err(|e| e.under("--cyclictest-json"))?;
        out.commit()?;
    }
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The run's length is bounded as a product: each flag within its own bound is not enough.
    #[test]
    fn the_run_length_is_bounded_before_the_run() {
        assert!(check_run_length(10_000, 200e-6).is_ok());
        assert!(check_run_length(6_000_000, 200e-6).is_ok());
        let e = check_run_length(10_000_000, 1.0).unwrap_err().to_string();
        for want in [
            "--samples 10000000",
            "--period 1 s",
            "3e7 s",
            "at most 3600 s",
        ] {
            assert!(e.contains(want), "{want}: {e}");
        }
        assert!(check_run_length(6_000_001, 200e-6).is_err());
    }

    /// cyclictest's layout: every key its scripts read, a histogram holding every wake-up, min <= avg <=
    /// max in us.
    #[test]
    fn the_cyclictest_json_has_cyclictests_layout() {
        let r = run_wakeup(50, 200_000, None, None);
        let j = r.cyclictest_json("deltaloop bench wakeup --samples 50");
        for k in [
            "file_version",
            "cmdline:",
            "cmdline",
            "sysinfo",
            "num_threads",
            "resolution_in_ns",
        ] {
            assert!(!j[k].is_null(), "{k}: {j}");
        }
        assert_eq!(j["num_threads"], 3);
        assert_eq!(j["resolution_in_ns"], 0);
        for t in ["0", "1", "2"] {
            let th = &j["thread"][t];
            let total: u64 = th["histogram"]
                .as_object()
                .unwrap()
                .values()
                .map(|v| v.as_u64().unwrap())
                .sum();
            assert_eq!(total, 50, "{th}");
            assert_eq!(th["cycles"], 50);
            let (min, avg, max) = (
                th["min"].as_f64().unwrap(),
                th["avg"].as_f64().unwrap(),
                th["max"].as_f64().unwrap(),
            );
            assert!(min <= avg + 0.01 && avg <= max + 1.0, "{th}");
            assert!(!th["cpu"].is_null());
        }
    }

    /// The histogram holds every wake-up exactly once, in every mode, and the quantiles are ordered.
    #[test]
    fn buckets_hold_every_wakeup() {
        let r = run_wakeup(50, 200_000, None, None);
        assert_eq!(r.modes.len(), 3);
        for m in &r.modes {
            assert_eq!(m.buckets.iter().sum::<u64>(), 50, "{m:?}");
            let p = m.latency_ns;
            assert!(p.p50 <= p.p99 && p.p99 <= p.max, "{p:?}");
        }
        assert!(r.hybrid_margin_ns >= 10_000);
    }
}
