//! The host state a criterion run was taken in, printed before and after its benches: the same-run
//! cache-line ping-pong between the first two allowed cores (one way, p50, ns) and the fixed-work compute
//! probe (2 000 dependent multiply-adds, median, ns) that each round of `deltaloop bench min-ts` records
//! (`src/bench/rounds.rs`). A criterion figure of another day is comparable to today's only where these
//! two are: on this VM the same RK4 step took 252 ns one day and 350 ns another with the same code
//! (docs/benchmarks.md, "How far to trust each figure").
//!
//! Included with `#[path]` by each bench of `benches/` (they are separate crates), which then replace
//! `criterion_main!` by a `main` that calls [`main_with_host_state`].

use deltaloop::bench::work_probe::compute_probe_ns;
use deltaloop::runtime::host::cores::allowed_cores;
use deltaloop::runtime::time::clock::Clock;

/// One reading of the host.
pub struct HostState {
    /// One way, p50 over 201 samples of 200 round trips, ns; `None` on one core.
    pub pingpong_p50_ns: Option<u64>,
    /// The compute probe's median on the first allowed core, ns.
    pub compute_probe_ns: f64,
}

/// Reads the host now.
pub fn measure() -> HostState {
    let cores = allowed_cores();
    let pingpong_p50_ns = (cores.len() >= 2)
        .then(|| {
            let clock = Clock::start();
            deltaloop_channels::pingpong_one_way_ns(
                201,
                200,
                Some((cores[0], cores[1])),
                move || clock.now_ns(),
            )
            .ok()
        })
        .flatten()
        .map(|p| {
            let mut v = p.one_way_ns;
            v.sort_unstable();
            v[v.len() / 2]
        });
    HostState {
        pingpong_p50_ns,
        compute_probe_ns: compute_probe_ns(cores.first().copied()),
    }
}

impl std::fmt::Display for HostState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.pingpong_p50_ns {
            Some(p) => write!(f, "ping-pong p50 {p} ns one way, ")?,
            None => write!(f, "ping-pong: one core only, ")?,
        }
        write!(f, "compute probe {:.0} ns", self.compute_probe_ns)
    }
}

/// Runs `benches` (a `criterion_group!`) between two readings of the host, printed on standard output,
/// then criterion's summary, as `criterion_main!` would.
pub fn main_with_host_state(benches: fn()) {
    let before = measure();
    println!("host state before: {before}");
    benches();
    criterion::Criterion::default()
        .configure_from_args()
        .final_summary();
    let after = measure();
    println!("host state before: {before}; after: {after} (benches/support/host_state.rs)");
}
