//! Latency histograms as HdrHistogram's interval log (`--hlog FILE`), which HistogramLogAnalyzer,
//! hdr-plot and HdrHistogram's `HistogramLogProcessor` read: tagged interval histograms, values in ns,
//! compressed V2 encoding, interval starts in s from the log's `BaseTime`.
//!
//! - [`Log`]: the log being built, each interval encoded as it comes (a few hundred bytes each), so a
//!   long run or a benchmark's many rounds keep no histogram in memory;
//! - [`Seconds`]: a run's intervals of about a second, cut off the real-time threads from the mirror the
//!   stages count into ([`crate::runtime::account::seconds`]), tagged and checked against the run's
//!   whole-run histograms at its end;
//! - [`read`]: the intervals of a log, decoded (what the tests check).

use std::io::Read as _;
use std::time::{Duration, Instant, SystemTime};

use base64::Engine as _;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, Serializer as _, V2DeflateSerializer};
use hdrhistogram::Histogram;

use crate::runtime::account::seconds::{Sampler, Slice, E2E, JITTER0, LINK0, NODE0, SLOTS};
use crate::runtime::placement::NodeId;
use crate::runtime::RunReport;

/// Why a log could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum HlogError {
    /// A tag HdrHistogram's format cannot hold (a comma, a space, a line break).
    #[error("histogram tag `{0}`: a tag may not hold ',', ' ' or a line break")]
    BadTag(String),
    /// The writer failed (it writes to memory: only on a bug).
    #[error("interval log: {0}")]
    Write(String),
    /// A log that does not parse, or a histogram that does not decode.
    #[error("interval log: {0}")]
    Read(String),
}

/// A histogram with its tag (`e2e`, `node_control`, `link_plant_encoder`, `release_jitter_w0`).
pub type Tagged = (String, Histogram<u64>);

/// One interval of a log: its tag, its start from the log's base time, its length, and its histogram.
#[derive(Debug, Clone)]
pub struct Interval {
    /// The tag (empty: untagged).
    pub tag: String,
    /// Its start after the log's `BaseTime`.
    pub start: Duration,
    /// Its length.
    pub length: Duration,
    /// The values recorded in it, ns.
    pub hist: Histogram<u64>,
}

/// A tag as the format holds it: every ',', ' ', '\r' and '\n' of `s` made a '-' (a benchmark's
/// configuration `split chained rtrb` is the tag prefix `split-chained-rtrb`).
pub fn tag_safe(s: &str) -> String {
    s.chars()
        .map(|c| {
            if matches!(c, ',' | ' ' | '\r' | '\n') {
                '-'
            } else {
                c
            }
        })
        .collect()
}

/// One interval line, its histogram encoded.
#[derive(Debug, Clone)]
struct Line {
    tag: String,
    start: Duration,
    length: Duration,
    max: u64,
    encoded: String,
}

/// An interval log being built: each interval is encoded when it is added.
#[derive(Debug, Default)]
pub struct Log {
    lines: Vec<Line>,
}

/// `h` in the V2 deflate encoding, base64 (as the log holds it).
fn encode(h: &Histogram<u64>) -> Result<String, HlogError> {
    let mut bytes = Vec::new();
    V2DeflateSerializer::new()
        .serialize(h, &mut bytes)
        .map_err(|e| HlogError::Write(format!("{e:?}")))?;
    Ok(base64::engine::general_purpose::STANDARD.encode(bytes))
}

impl Log {
    /// An empty log.
    pub fn new() -> Log {
        Log::default()
    }

    /// Adds the interval `[start, start + length)` after the base time with histogram `h` under `tag`.
    ///
    /// # Errors
    /// A tag the format cannot hold, or (only on a bug) the encoder's error.
    pub fn push(
        &mut self,
        tag: &str,
        start: Duration,
        length: Duration,
        h: &Histogram<u64>,
    ) -> Result<(), HlogError> {
        if Tag::new(tag).is_none() {
            return Err(HlogError::BadTag(tag.to_string()));
        }
        self.lines.push(Line {
            tag: tag.to_string(),
            start,
            length,
            max: h.max(),
            encoded: encode(h)?,
        });
        Ok(())
    }

    /// Intervals added so far.
    pub fn len(&self) -> usize {
        self.lines.len()
    }

    /// Whether none was added.
    pub fn is_empty(&self) -> bool {
        self.lines.is_empty()
    }

    /// The log's text: `comment` lines, a line saying what the intervals are (`intervals`), `StartTime`
    /// and `BaseTime` at `start` (the wall-clock instant interval starts count from), then the intervals
    /// in the order they were added, as HdrHistogram's writer writes them.
    ///
    /// # Errors
    /// Only on a bug (the writer writes to memory).
    pub fn finish(
        &self,
        start: SystemTime,
        comment: &[String],
        intervals: &str,
    ) -> Result<Vec<u8>, HlogError> {
        let mut buf = Vec::new();
        let mut ser = V2DeflateSerializer::new();
        let mut b = IntervalLogWriterBuilder::new();
        for c in comment {
            b.add_comment(c);
        }
        b.add_comment(&format!("values in ns; {intervals}"));
        b.with_start_time(start).with_base_time(start);
        b.begin_log_with(&mut buf, &mut ser)
            .map_err(|e| HlogError::Write(e.to_string()))?;
        use std::fmt::Write as _;
        let mut text = String::new();
        for l in &self.lines {
            // the writer's own layout: `Tag=T,start,length,max,histogram` (s to 3 decimals, max in ns)
            let _ = writeln!(
                text,
                "Tag={},{:.3},{:.3},{:.3},{}",
                l.tag,
                l.start.as_secs_f64(),
                l.length.as_secs_f64(),
                l.max as f64,
                l.encoded
            );
        }
        buf.extend_from_slice(text.as_bytes());
        Ok(buf)
    }
}

/// The log of whole-run histograms: each of `histograms` one interval of length `run` from `start`.
///
/// # Errors
/// A tag the format cannot hold, or (only on a bug) the writer's error.
pub fn write(
    histograms: &[Tagged],
    start: SystemTime,
    run: Duration,
    comment: &[String],
) -> Result<Vec<u8>, HlogError> {
    let mut log = Log::new();
    for (tag, h) in histograms {
        log.push(tag, Duration::ZERO, run, h)?;
    }
    log.finish(start, comment, "one interval per tag: the whole run")
}

/// The intervals of a log (untagged ones get the tag ``), in its order.
///
/// # Errors
/// A line that does not parse, or a histogram that does not decode.
pub fn read(log: &[u8]) -> Result<Vec<Interval>, HlogError> {
    let mut out = Vec::new();
    let mut de = Deserializer::new();
    for e in IntervalLogIterator::new(log) {
        let e = e.map_err(|e| HlogError::Read(format!("{e:?}")))?;
        if let LogEntry::Interval(ih) = e {
            let bytes = base64::engine::general_purpose::STANDARD
                .decode(ih.encoded_histogram())
                .map_err(|e| HlogError::Read(e.to_string()))?;
            let mut r = std::io::Cursor::new(bytes);
            let h: Histogram<u64> = de
                .deserialize(&mut r)
                .map_err(|e| HlogError::Read(format!("{e:?}")))?;
            let mut rest = Vec::new();
            let _ = r.read_to_end(&mut rest);
            out.push(Interval {
                tag: ih.tag().map_or(String::new(), |t| t.as_str().to_string()),
                start: ih.start_timestamp(),
                length: ih.duration(),
                hist: h,
            });
        }
    }
    Ok(out)
}

/// How long an interval of [`Seconds`] lasts at least: a second.
pub const INTERVAL: Duration = Duration::from_secs(1);

/// One cut of [`Seconds`]: its start, its length, and each slot's histogram (its max, ns, and its encoding).
type Cut = (Duration, Duration, Vec<(u64, String)>);

/// A run's intervals of about a second. Made before the run (it enables the stages' mirror), ticked
/// from the CLI's progress calls (a few times a second, off the real-time threads: each tick past a
/// second since the last cut cuts an interval), finished with the run's report.
#[derive(Debug)]
pub struct Seconds {
    sampler: Sampler,
    t0: Instant,
    last: Duration,
    /// Per cut: its start, length, and the slots' histograms encoded.
    cuts: Vec<Cut>,
    sums: Vec<Histogram<u64>>,
    err: Option<HlogError>,
}

impl Default for Seconds {
    fn default() -> Self {
        Self::start()
    }
}

impl Drop for Seconds {
    fn drop(&mut self) {
        crate::runtime::account::seconds::disable();
    }
}

impl Seconds {
    /// Zeroes the stages' mirror and lets them count into it; the intervals count from now.
    pub fn start() -> Seconds {
        crate::runtime::account::seconds::enable();
        let sampler = Sampler::new();
        Seconds {
            sums: (0..SLOTS).map(|_| empty()).collect(),
            sampler,
            t0: Instant::now(),
            last: Duration::ZERO,
            cuts: Vec::new(),
            err: None,
        }
    }

    /// Cuts an interval if a second or more went by since the last cut. Off the loop only.
    pub fn tick(&mut self) {
        if self.t0.elapsed() - self.last >= INTERVAL {
            self.cut();
        }
    }

    fn cut(&mut self) {
        let now = self.t0.elapsed();
        let slices: Vec<Slice> = self.sampler.take();
        let mut enc = Vec::with_capacity(slices.len());
        for s in &slices {
            let _ = self.sums[s.slot].add(&s.hist);
            match encode(&s.hist) {
                Ok(e) => enc.push((s.hist.max(), e)),
                Err(e) => {
                    self.err.get_or_insert(e);
                    enc.push((0, String::new()));
                }
            }
        }
        self.cuts.push((self.last, now - self.last, enc));
        self.last = now;
    }

    /// The log of the run `report` describes (call right after the run, before anything else runs the
    /// loop): its last interval cut now, each slot tagged as the report's histograms are. A tag whose
    /// intervals do not add up to the report's whole-run histogram (which would be a bug) gets one
    /// interval, the run, instead; `Ok` carries those tags, for a warning.
    ///
    /// # Errors
    /// A tag the format cannot hold, or (only on a bug) the encoder's error.
    pub fn finish(mut self, report: &RunReport) -> Result<(Log, Vec<String>), HlogError> {
        self.cut();
        crate::runtime::account::seconds::disable();
        if let Some(e) = self.err.take() {
            return Err(e);
        }
        let run = self.last;
        let slot_of = |tag: &str| -> Option<usize> {
            if tag == "e2e" {
                return Some(E2E);
            }
            if let Some(n) = tag.strip_prefix("node_") {
                return n.parse::<NodeId>().ok().map(|n| NODE0 + n.index());
            }
            if let Some(l) = tag.strip_prefix("link_") {
                let names = [
                    "plant_encoder",
                    "encoder_control",
                    "control_dac",
                    "dac_plant",
                ];
                return names.iter().position(|x| *x == l).map(|i| LINK0 + i);
            }
            let w: usize = tag.strip_prefix("release_jitter_w")?.parse().ok()?;
            let first = report
                .workers
                .get(w)?
                .nodes
                .iter()
                .filter_map(|n| n.parse::<NodeId>().ok());
            first.map(|n| n.index()).min().map(|i| JITTER0 + i)
        };
        let mut log = Log::new();
        let mut whole = Vec::new();
        let mut split = Vec::new();
        for (tag, h) in &report.histograms {
            match slot_of(tag) {
                Some(s) if h == &self.sums[s] => split.push((tag.as_str(), s)),
                _ => whole.push((tag.clone(), h)),
            }
        }
        for (start, length, enc) in &self.cuts {
            for (tag, s) in &split {
                let (max, e) = &enc[*s];
                if Tag::new(tag).is_none() {
                    return Err(HlogError::BadTag(tag.to_string()));
                }
                log.lines.push(Line {
                    tag: tag.to_string(),
                    start: *start,
                    length: *length,
                    max: *max,
                    encoded: e.clone(),
                });
            }
        }
        for (tag, h) in &whole {
            log.push(tag, Duration::ZERO, run, h)?;
        }
        Ok((log, whole.into_iter().map(|w| w.0).collect()))
    }
}

/// The interval log of a benchmark's rounds (`bench min-ts --hlog`, `budget --hlog`): each round's run of
/// each configuration adds its intervals under tags prefixed by the configuration and the round
/// (`split-chained-rtrb_r0_e2e`), an interval per second for the runtime's runs, one for the plain loop's
/// (it keeps whole-run histograms only); their starts count from the benchmark's start.
#[derive(Debug)]
pub struct Rounds {
    log: Log,
    t0: Instant,
    start: SystemTime,
    prefix: String,
}

impl Default for Rounds {
    fn default() -> Self {
        Self::new()
    }
}

impl Rounds {
    /// An empty log whose intervals count from now.
    pub fn new() -> Rounds {
        Rounds {
            log: Log::new(),
            t0: Instant::now(),
            start: SystemTime::now(),
            prefix: String::new(),
        }
    }

    /// The runs that follow are configuration `config`'s in round `round` (from 0).
    pub fn begin(&mut self, config: &str, round: usize) {
        self.prefix = format!("{}_r{round}_", tag_safe(config));
    }

    /// Adds a runtime run's intervals: `seconds` were started before it and ticked during it, `report` is
    /// its report.
    ///
    /// # Errors
    /// As [`Seconds::finish`].
    pub fn add_run(&mut self, seconds: Seconds, report: &RunReport) -> Result<(), HlogError> {
        let offset = seconds.t0.saturating_duration_since(self.t0);
        let (log, _whole) = seconds.finish(report)?;
        for mut l in log.lines {
            l.tag = format!("{}{}", self.prefix, l.tag);
            l.start += offset;
            self.log.lines.push(l);
        }
        Ok(())
    }

    /// Adds one interval per histogram of a run that began at `began` and ends now (the plain loop's).
    ///
    /// # Errors
    /// A tag the format cannot hold, or (only on a bug) the encoder's error.
    pub fn add_whole(
        &mut self,
        began: Instant,
        histograms: &[(&str, &Histogram<u64>)],
    ) -> Result<(), HlogError> {
        let start = began.saturating_duration_since(self.t0);
        let length = began.elapsed();
        for (tag, h) in histograms {
            self.log
                .push(&format!("{}{tag}", self.prefix), start, length, h)?;
        }
        Ok(())
    }

    /// Intervals added so far.
    pub fn len(&self) -> usize {
        self.log.len()
    }

    /// Whether none was added.
    pub fn is_empty(&self) -> bool {
        self.log.is_empty()
    }

    /// The log's text, `comment` first.
    ///
    /// # Errors
    /// Only on a bug.
    pub fn finish(&self, comment: &[String]) -> Result<Vec<u8>, HlogError> {
        self.log.finish(
            self.start,
            comment,
            "tags CONFIGURATION_rROUND_HISTOGRAM; an interval per second of each round's run (wall clock, \
             the last one shorter), one per run for the plain loop",
        )
    }
}

/// An empty histogram of the report's bounds.
fn empty() -> Histogram<u64> {
    Histogram::new_with_bounds(
        1,
        crate::runtime::account::metrics::HIST_HIGH_NS,
        crate::runtime::account::metrics::HIST_SIGFIG,
    )
    .expect("constant histogram bounds are valid")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_read_back_with_their_tags_and_times() {
        let mut a = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
        for v in [100u64, 2_000, 35_000, 1_000_000] {
            a.record(v).unwrap();
        }
        let b = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).unwrap();
        let log = write(
            &[("e2e".into(), a.clone()), ("link_plant_encoder".into(), b)],
            SystemTime::UNIX_EPOCH + Duration::from_secs(1_700_000_000),
            Duration::from_secs(2),
            &["deltaloop run".into()],
        )
        .unwrap();
        let text = String::from_utf8_lossy(&log);
        assert!(
            text.contains("#deltaloop run") && text.contains("Tag=e2e,0.000,2.000,"),
            "{text}"
        );
        let back = read(&log).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[0].tag, "e2e");
        assert_eq!(back[0].hist, a);
        assert_eq!(back[0].length, Duration::from_secs(2));
        assert_eq!(back[1].hist.len(), 0);
        assert!(matches!(
            write(
                &[("a b".into(), a.clone())],
                SystemTime::now(),
                Duration::ZERO,
                &[]
            ),
            Err(HlogError::BadTag(_))
        ));
        // intervals added one by one keep their starts, in order
        let mut log = Log::new();
        log.push(
            "x",
            Duration::from_millis(1_500),
            Duration::from_secs(1),
            &a,
        )
        .unwrap();
        log.push(
            "x",
            Duration::from_millis(2_500),
            Duration::from_secs(1),
            &a,
        )
        .unwrap();
        let back = read(&log.finish(SystemTime::now(), &[], "test").unwrap()).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[1].start, Duration::from_millis(2_500));
        assert_eq!(back[1].hist, a);
        assert_eq!(tag_safe("split chained,rtrb"), "split-chained-rtrb");
    }
}
