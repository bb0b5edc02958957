//! Latency histograms as HdrHistogram's interval log (`--hlog FILE`), which HistogramLogAnalyzer,
//! hdr-plot and HdrHistogram's `HistogramLogProcessor` read: one tagged interval per histogram, values in
//! ns, compressed V2 encoding. The runtime keeps one histogram per node, link and worker for the whole run
//! (not one per second), so each tag has one interval: the run.

use std::io::Read as _;
use std::time::{Duration, SystemTime};

use base64::Engine as _;
use hdrhistogram::serialization::interval_log::{
    IntervalLogIterator, IntervalLogWriterBuilder, LogEntry, Tag,
};
use hdrhistogram::serialization::{Deserializer, V2DeflateSerializer};
use hdrhistogram::Histogram;

/// Why a log could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum HlogError {
    /// A tag HdrHistogram's format cannot hold (a comma, a space, a newline).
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

/// The log of `histograms`, each one interval from 0 to `run` after `start` (the run's wall-clock start),
/// with `comment` lines first.
///
/// # Errors
/// A tag the format cannot hold, or (only on a bug) the writer's error.
pub fn write(
    histograms: &[Tagged],
    start: SystemTime,
    run: Duration,
    comment: &[String],
) -> Result<Vec<u8>, HlogError> {
    let mut buf = Vec::new();
    let mut ser = V2DeflateSerializer::new();
    let mut b = IntervalLogWriterBuilder::new();
    for c in comment {
        b.add_comment(c);
    }
    b.add_comment("values in ns; one interval per tag: the whole run");
    b.with_start_time(start).with_base_time(start);
    let mut w = b
        .begin_log_with(&mut buf, &mut ser)
        .map_err(|e| HlogError::Write(e.to_string()))?;
    for (tag, h) in histograms {
        let t = Tag::new(tag).ok_or_else(|| HlogError::BadTag(tag.clone()))?;
        w.write_histogram(h, Duration::ZERO, run, Some(t))
            .map_err(|e| HlogError::Write(format!("{e:?}")))?;
    }
    Ok(buf)
}

/// The tagged histograms of a log (untagged ones get the tag ``), in its order.
///
/// # Errors
/// A line that does not parse, or a histogram that does not decode.
pub fn read(log: &[u8]) -> Result<Vec<Tagged>, HlogError> {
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
            out.push((
                ih.tag().map_or(String::new(), |t| t.as_str().to_string()),
                h,
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_read_back_with_their_tags() {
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
            text.contains("#deltaloop run") && text.contains("Tag=e2e,"),
            "{text}"
        );
        let back = read(&log).unwrap();
        assert_eq!(back.len(), 2);
        assert_eq!(back[0].0, "e2e");
        assert_eq!(back[0].1, a);
        assert_eq!(back[1].1.len(), 0);
        assert!(matches!(
            write(&[("a b".into(), a)], SystemTime::now(), Duration::ZERO, &[]),
            Err(HlogError::BadTag(_))
        ));
    }
}
