//! Latency histograms with fixed bounds (recorded without allocation inside the loop) and their summaries.

use hdrhistogram::Histogram;
use serde::Serialize;

/// Highest value a latency histogram holds, ns (60 s); larger values saturate to it.
pub const HIST_HIGH_NS: u64 = 60_000_000_000;
/// Significant figures of the latency histograms.
pub const HIST_SIGFIG: u8 = 3;

/// A latency histogram in ns with fixed bounds: all memory is allocated here, `record` never allocates
/// (auto-resize is off) and saturates values above [`HIST_HIGH_NS`].
#[derive(Debug, Clone)]
pub struct LatencyHist {
    hist: Histogram<u64>,
}

/// A histogram as hdrhistogram's V2 serialization (uncompressed), for a record that crosses a process
/// boundary ([`crate::runtime::stage::handback`]): the same counts, bounds and significant figures read back.
pub mod hist_bytes {
    use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
    use hdrhistogram::Histogram;

    /// The bytes of `h`.
    pub fn to_bytes(h: &Histogram<u64>) -> Vec<u8> {
        let mut out = Vec::new();
        // writing into memory fails only on a histogram V2 cannot hold (none of ours)
        let _ = V2Serializer::new().serialize(h, &mut out);
        out
    }

    /// The histogram of `bytes` ([`to_bytes`]'s).
    ///
    /// # Errors
    /// The bytes are no V2 histogram.
    pub fn from_bytes(
        bytes: &[u8],
    ) -> Result<Histogram<u64>, hdrhistogram::serialization::DeserializeError> {
        Deserializer::new().deserialize(&mut std::io::Cursor::new(bytes))
    }

    /// `serde(with = ..)` for a `Histogram<u64>` field.
    pub fn serialize<S: serde::Serializer>(h: &Histogram<u64>, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(&to_bytes(h))
    }

    /// `serde(with = ..)` for a `Histogram<u64>` field.
    pub fn deserialize<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Histogram<u64>, D::Error> {
        let b: serde_bytes_vec::Bytes = serde::Deserialize::deserialize(d)?;
        from_bytes(&b.0).map_err(|e| serde::de::Error::custom(format!("a V2 histogram: {e:?}")))
    }

    mod serde_bytes_vec {
        /// Bytes read from a byte string or a sequence of numbers.
        pub struct Bytes(pub Vec<u8>);

        impl<'de> serde::Deserialize<'de> for Bytes {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Bytes, D::Error> {
                struct V;
                impl<'de> serde::de::Visitor<'de> for V {
                    type Value = Bytes;
                    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                        f.write_str("bytes")
                    }
                    fn visit_bytes<E: serde::de::Error>(self, v: &[u8]) -> Result<Bytes, E> {
                        Ok(Bytes(v.to_vec()))
                    }
                    fn visit_byte_buf<E: serde::de::Error>(self, v: Vec<u8>) -> Result<Bytes, E> {
                        Ok(Bytes(v))
                    }
                    fn visit_seq<A: serde::de::SeqAccess<'de>>(
                        self,
                        mut a: A,
                    ) -> Result<Bytes, A::Error> {
                        let mut v = Vec::new();
                        while let Some(b) = a.next_element::<u8>()? {
                            v.push(b);
                        }
                        Ok(Bytes(v))
                    }
                }
                // (ciborium reads byte strings longer than its 4 kB scratch only as a buffer)
                d.deserialize_byte_buf(V)
            }
        }
    }
}

impl serde::Serialize for LatencyHist {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        hist_bytes::serialize(&self.hist, s)
    }
}

impl<'de> serde::Deserialize<'de> for LatencyHist {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<LatencyHist, D::Error> {
        let hist = hist_bytes::deserialize(d)?;
        // a histogram of other bounds would saturate differently: take its counts into ours
        let mut own = LatencyHist::new();
        if hist.low() == 1 && hist.high() == HIST_HIGH_NS && hist.sigfig() == HIST_SIGFIG {
            own.hist = hist;
        } else {
            own.hist
                .add(&hist)
                .map_err(|e| serde::de::Error::custom(format!("{e:?}")))?;
        }
        Ok(own)
    }
}

impl Default for LatencyHist {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHist {
    /// An empty histogram over 1 ns .. 60 s with 3 significant figures.
    pub fn new() -> LatencyHist {
        LatencyHist {
            hist: Histogram::new_with_bounds(1, HIST_HIGH_NS, HIST_SIGFIG)
                .expect("constant histogram bounds are valid"),
        }
    }

    /// Records one value, ns (0 is recorded as the lowest bucket, values above the bound saturate).
    #[inline]
    pub fn record(&mut self, ns: u64) {
        self.hist.saturating_record(ns.max(1));
    }

    /// The histogram itself (1 ns .. [`HIST_HIGH_NS`], [`HIST_SIGFIG`] significant figures).
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// The number of values recorded.
    pub fn len(&self) -> u64 {
        self.hist.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.hist.is_empty()
    }

    /// Adds another histogram's counts.
    pub fn merge(&mut self, other: &LatencyHist) {
        self.hist.add(&other.hist).expect("same bounds");
    }

    /// The summary (p50, p99, p99.9, max).
    pub fn summary(&self) -> Quantiles {
        if self.hist.is_empty() {
            return Quantiles::default();
        }
        Quantiles {
            count: self.hist.len(),
            p50: self.hist.value_at_quantile(0.5),
            p99: self.hist.value_at_quantile(0.99),
            p999: self.hist.value_at_quantile(0.999),
            max: self.hist.max(),
        }
    }

    /// The fraction of values strictly above `ns`.
    pub fn fraction_above(&self, ns: u64) -> f64 {
        if self.hist.is_empty() {
            return 0.0;
        }
        let at_or_below = self.hist.count_between(0, ns);
        1.0 - at_or_below as f64 / self.hist.len() as f64
    }
}

/// p50, p99, p99.9 and max of a latency histogram, ns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Quantiles {
    /// Number of values.
    pub count: u64,
    /// Median, ns.
    pub p50: u64,
    /// 99th percentile, ns.
    pub p99: u64,
    /// 99.9th percentile, ns.
    pub p999: u64,
    /// Largest, ns.
    pub max: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_of_known_values() {
        let mut h = LatencyHist::new();
        for v in 1..=1000u64 {
            h.record(v * 100);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50 as i64 - 50_000).abs() <= 50, "{s:?}");
        assert!((s.p99 as i64 - 99_000).abs() <= 100, "{s:?}");
        assert!((s.max as i64 - 100_000).abs() <= 100, "{s:?}");
        assert!((h.fraction_above(90_000) - 0.1).abs() < 0.002);
    }

    #[test]
    fn saturates_instead_of_failing() {
        let mut h = LatencyHist::new();
        h.record(u64::MAX);
        h.record(0);
        assert_eq!(h.len(), 2);
        assert!(h.summary().max >= HIST_HIGH_NS / 2);
    }
}
