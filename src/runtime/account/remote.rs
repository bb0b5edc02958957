//! What a run's report says of a worker on another host (`%host=ADDR:PORT`, `deltaloop worker
//! --listen`): its address and the offset of its host's clock against this one's, as estimated from
//! round trips on the control channel (never measured).

/// The note every remote worker's entry carries: which figures need the clock offset and which do not.
pub const CLOCK_NOTE: &str = "the clock offset is estimated (NTP's four instants over the control \
     channel, the round trip with the least delay kept), never measured: the true offset lies within \
     the estimate +- its uncertainty. The sample-to-latch latency needs no offset: the I/O host samples \
     and latches on one clock. The remote worker's clock is its host's CLOCK_MONOTONIC placed on this \
     run's clock by the estimate, so its release instants are this run's to within the uncertainty.";

/// One worker that ran on another host.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RemoteWorkerReport {
    /// Its index in the placement.
    pub worker: usize,
    /// The address of the `deltaloop worker --listen` that ran it.
    pub address: String,
    /// Its host's clock minus this run's clock, ns: an estimate.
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
    /// The links with one end on this worker and the other on this host (`encoder->control`, ...):
    /// their hop latencies in the report's `links` are a send instant on one host's clock and a
    /// receive instant on the other's, so they hold the offset's error (within its uncertainty): an
    /// estimate, not a measurement.
    #[serde(default)]
    pub links_across_hosts: Vec<String>,
    /// [`CLOCK_NOTE`].
    pub note: String,
}
