//! The raw core-to-core baseline: one cache line (an `AtomicU64`) bounced between two threads.
//!
//! This is the floor under every link's hop latency: a link cannot deliver a message from one core to
//! another faster than the cache line holding its index moves. `bench min-ts` reports it as
//! `pingpong_one_way_ns`.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Barrier;

use crossbeam::utils::CachePadded;

/// Spins before a waiting thread also yields its time slice, so the measurement cannot hang on a
/// single-core machine (on two free cores a bounce takes well under this many spins).
const SPINS_BEFORE_YIELD: u32 = 1 << 16;

/// Bad arguments to [`pingpong_one_way_ns`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PingPongError {
    /// `rounds_per_sample` was 0.
    #[error("rounds_per_sample is 0 (minimum 1)")]
    ZeroRounds,
    /// The clock went backwards during a sample.
    #[error("clock went backwards: {start_ns} ns then {end_ns} ns")]
    ClockBackwards {
        /// Reading before the sample (ns).
        start_ns: u64,
        /// Reading after the sample (ns).
        end_ns: u64,
    },
}

/// Result of [`pingpong_one_way_ns`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PingPong {
    /// One value per sample: the sample's round-trip time divided by `2 * rounds_per_sample` (ns,
    /// truncated).
    pub one_way_ns: Vec<u64>,
    /// The cores the two threads were pinned to, or `None` when no pinning was asked for or it failed.
    pub pinned: Option<(usize, usize)>,
}

fn wait_for(cell: &AtomicU64, want: u64) {
    let mut spins = 0u32;
    while cell.load(Ordering::Acquire) != want {
        std::hint::spin_loop();
        spins += 1;
        if spins == SPINS_BEFORE_YIELD {
            spins = 0;
            std::thread::yield_now();
        }
    }
}

fn pin_to(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

/// Measures the one-way core-to-core latency of a cache line: thread A writes `2k + 1`, thread B
/// waits for it and writes `2k + 2`, A waits for that; `rounds_per_sample` such round trips make one
/// sample, timed with the passed-in clock `now_ns` (ns, read only by thread A, twice per sample).
///
/// `pin`: core ids for threads A and B (`core_affinity`); `None` leaves placement to the OS. Both
/// threads are spawned (scoped), so the caller's own affinity is untouched. The clock overhead is
/// amortised over the rounds: use `rounds_per_sample` of 100 or more for a clean number.
///
/// # Errors
/// [`PingPongError::ZeroRounds`] if `rounds_per_sample == 0`; [`PingPongError::ClockBackwards`] if
/// `now_ns` decreases.
///
/// ```
/// use std::time::Instant;
/// let t0 = Instant::now();
/// let r = deltaloop_channels::pingpong_one_way_ns(5, 100, None, move || t0.elapsed().as_nanos() as u64)
///     .unwrap();
/// assert_eq!(r.one_way_ns.len(), 5);
/// ```
pub fn pingpong_one_way_ns<C>(
    samples: usize,
    rounds_per_sample: u32,
    pin: Option<(usize, usize)>,
    mut now_ns: C,
) -> Result<PingPong, PingPongError>
where
    C: FnMut() -> u64 + Send,
{
    if rounds_per_sample == 0 {
        return Err(PingPongError::ZeroRounds);
    }
    let cell = CachePadded::new(AtomicU64::new(0));
    let ready = Barrier::new(2);
    let total_rounds = samples as u64 * u64::from(rounds_per_sample);
    let (result, pinned_b) = std::thread::scope(|s| {
        let b = s.spawn(|| {
            let ok = pin.map(|(_, cb)| pin_to(cb)).unwrap_or(false);
            ready.wait();
            for k in 0..total_rounds {
                wait_for(&cell, 2 * k + 1);
                cell.store(2 * k + 2, Ordering::Release);
            }
            ok
        });
        let a = s.spawn(|| {
            let ok = pin.map(|(ca, _)| pin_to(ca)).unwrap_or(false);
            ready.wait();
            let mut out = Vec::with_capacity(samples);
            let mut k = 0u64;
            let mut err = None;
            for _ in 0..samples {
                let t0 = now_ns();
                for _ in 0..rounds_per_sample {
                    cell.store(2 * k + 1, Ordering::Release);
                    wait_for(&cell, 2 * k + 2);
                    k += 1;
                }
                let t1 = now_ns();
                match t1.checked_sub(t0) {
                    Some(d) => out.push(d / (2 * u64::from(rounds_per_sample))),
                    None if err.is_none() => {
                        err = Some(PingPongError::ClockBackwards {
                            start_ns: t0,
                            end_ns: t1,
                        })
                    }
                    None => {}
                }
            }
            (out, ok, err)
        });
        let (out, ok_a, err) = a.join().expect("ping-pong thread A panicked");
        let ok_b = b.join().expect("ping-pong thread B panicked");
        ((out, ok_a, err), ok_b)
    });
    let (one_way_ns, pinned_a, err) = result;
    if let Some(e) = err {
        return Err(e);
    }
    Ok(PingPong {
        one_way_ns,
        pinned: if pinned_a && pinned_b { pin } else { None },
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn fake_clock_gives_exact_one_way_time() {
        // Clock advances 1000 ns per reading: each sample spans exactly 1000 ns over 2 * 50 hops.
        let t = AtomicU64::new(0);
        let r = pingpong_one_way_ns(4, 50, None, || t.fetch_add(1000, Ordering::Relaxed) + 1000)
            .unwrap();
        assert_eq!(r.one_way_ns, vec![10; 4]);
        assert_eq!(r.pinned, None);
    }

    #[test]
    fn zero_rounds_is_an_error() {
        assert_eq!(
            pingpong_one_way_ns(1, 0, None, || 0),
            Err(PingPongError::ZeroRounds)
        );
    }

    #[test]
    fn backwards_clock_is_an_error() {
        let t = AtomicU64::new(1_000_000);
        let e =
            pingpong_one_way_ns(2, 10, None, || t.fetch_sub(10, Ordering::Relaxed)).unwrap_err();
        assert!(matches!(e, PingPongError::ClockBackwards { .. }));
    }

    #[test]
    fn pinning_reports_what_happened() {
        let ncores = core_affinity::get_core_ids().map_or(0, |v| v.len());
        let t0 = std::time::Instant::now();
        let r = pingpong_one_way_ns(2, 20, Some((0, ncores.saturating_sub(1))), || {
            t0.elapsed().as_nanos() as u64
        })
        .unwrap();
        assert_eq!(r.one_way_ns.len(), 2);
        // A core id that does not exist cannot be pinned to.
        let r =
            pingpong_one_way_ns(1, 5, Some((0, 1000)), || t0.elapsed().as_nanos() as u64).unwrap();
        assert_eq!(r.pinned, None);
    }
}
