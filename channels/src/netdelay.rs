//! The network delay stage: a seeded, user-space stand-in for netem on the receiving side of a link.
//!
//! Each item (a datagram's frame, on a UDP link) is admitted at the instant the receiver took it from
//! its socket, lost with probability [`NetDelay::loss`], or held until its due time: admission +
//! [`NetDelay::delay_ns`] + a jitter drawn uniformly from the integers in `[-jitter_ns, +jitter_ns]`
//! (netem's default distribution; bounded, so the due time is never before admission since
//! `jitter_ns <= delay_ns` is required). The queue is first in, first out: an item is never released
//! before the one admitted before it (its due time is raised to that one's when the draw would put it
//! earlier), as on one path through one queue. The queue is preallocated and bounded
//! ([`NetDelay::capacity`]): an item that does not fit is a counted drop. The clock is passed in: the
//! stage never reads one.

use std::collections::VecDeque;

/// The largest one-way delay the stage takes, ns: 10 s.
pub const MAX_DELAY_NS: u64 = 10_000_000_000;
/// The largest queue the stage takes, items: 2^20.
pub const MAX_DELAY_CAPACITY: usize = 1 << 20;

/// What the stage does to each item.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NetDelay {
    /// The one-way delay added to each item, ns (`0..=MAX_DELAY_NS`).
    pub delay_ns: u64,
    /// The jitter, ns: each item's delay is drawn uniformly from the integers in
    /// `delay_ns - jitter_ns ..= delay_ns + jitter_ns` (`jitter_ns <= delay_ns`).
    pub jitter_ns: u64,
    /// The fraction of items lost, `0.0..=1.0`.
    pub loss: f64,
    /// The seed of the stage's generator: the same seed, the same draws.
    pub seed: u64,
    /// The most items the stage holds at once (`1..=MAX_DELAY_CAPACITY`).
    pub capacity: usize,
}

impl NetDelay {
    /// No delay, no jitter, no loss, room for `capacity` items.
    pub const fn none(capacity: usize) -> Self {
        NetDelay {
            delay_ns: 0,
            jitter_ns: 0,
            loss: 0.0,
            seed: 0,
            capacity,
        }
    }

    /// Checks every bound.
    ///
    /// # Errors
    /// [`NetDelayError`] naming the value and the bound it breaks.
    pub fn check(&self) -> Result<(), NetDelayError> {
        if self.delay_ns > MAX_DELAY_NS {
            return Err(NetDelayError::Delay {
                delay_ns: self.delay_ns,
                max_ns: MAX_DELAY_NS,
            });
        }
        if self.jitter_ns > self.delay_ns {
            return Err(NetDelayError::Jitter {
                jitter_ns: self.jitter_ns,
                delay_ns: self.delay_ns,
            });
        }
        if !(0.0..=1.0).contains(&self.loss) {
            return Err(NetDelayError::Loss { loss: self.loss });
        }
        if self.capacity == 0 || self.capacity > MAX_DELAY_CAPACITY {
            return Err(NetDelayError::Capacity {
                capacity: self.capacity,
                max: MAX_DELAY_CAPACITY,
            });
        }
        Ok(())
    }
}

/// A delay stage that cannot be made: the value and its bound.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum NetDelayError {
    /// The delay is above [`MAX_DELAY_NS`].
    #[error("delay {delay_ns} ns is above the largest, {max_ns} ns")]
    Delay {
        /// The delay given, ns.
        delay_ns: u64,
        /// [`MAX_DELAY_NS`].
        max_ns: u64,
    },
    /// The jitter is above the delay (a due time before the item arrived).
    #[error("jitter {jitter_ns} ns is above the delay {delay_ns} ns (the jitter may be at most the delay)")]
    Jitter {
        /// The jitter given, ns.
        jitter_ns: u64,
        /// The delay given, ns.
        delay_ns: u64,
    },
    /// The loss fraction is not in `0..=1` (or is NaN).
    #[error("loss {loss} is not a fraction in 0..=1")]
    Loss {
        /// The loss given.
        loss: f64,
    },
    /// The capacity is 0 or above [`MAX_DELAY_CAPACITY`].
    #[error("delay stage capacity {capacity} items is not in 1..={max}")]
    Capacity {
        /// The capacity given, items.
        capacity: usize,
        /// [`MAX_DELAY_CAPACITY`].
        max: usize,
    },
}

/// What became of one item offered to the stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Admit {
    /// Held until `due_ns`.
    Held {
        /// The instant it will be released, ns (the caller's clock).
        due_ns: u64,
    },
    /// Lost (the loss draw).
    Lost,
    /// The queue was full: dropped.
    Full,
}

/// The stage's counters.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct DelayStats {
    /// Items offered.
    pub offered: u64,
    /// Items lost by the loss draw.
    pub lost: u64,
    /// Items dropped because the queue was full.
    pub full_drops: u64,
    /// Items released.
    pub released: u64,
    /// Items whose due time was raised to keep the queue first in, first out.
    pub held_for_order: u64,
}

/// The stage: a bounded first-in first-out queue of `(due_ns, item)` and its generator.
#[derive(Debug)]
pub struct DelayStage<T> {
    cfg: NetDelay,
    queue: VecDeque<(u64, T)>,
    rng: SplitMix64,
    last_due_ns: u64,
    stats: DelayStats,
}

impl<T: Copy> DelayStage<T> {
    /// A stage for `cfg`; the queue's memory is allocated here, never after.
    ///
    /// # Errors
    /// [`NetDelay::check`]'s.
    pub fn new(cfg: NetDelay) -> Result<Self, NetDelayError> {
        cfg.check()?;
        Ok(DelayStage {
            cfg,
            queue: VecDeque::with_capacity(cfg.capacity),
            rng: SplitMix64(cfg.seed),
            last_due_ns: 0,
            stats: DelayStats::default(),
        })
    }

    /// What the stage does.
    pub fn config(&self) -> &NetDelay {
        &self.cfg
    }

    /// Offers `item`, arrived at `now_ns`. Two draws per item whatever becomes of it (the loss, then
    /// the jitter), so the draws of a seed do not depend on the queue.
    #[inline]
    pub fn push(&mut self, item: T, now_ns: u64) -> Admit {
        self.stats.offered = self.stats.offered.wrapping_add(1);
        let lost = self.cfg.loss > 0.0 && self.rng.unit() < self.cfg.loss;
        let delay = self.draw_delay_ns();
        if lost {
            self.stats.lost = self.stats.lost.wrapping_add(1);
            return Admit::Lost;
        }
        if self.queue.len() >= self.cfg.capacity {
            self.stats.full_drops = self.stats.full_drops.wrapping_add(1);
            return Admit::Full;
        }
        let mut due = now_ns.saturating_add(delay);
        if due < self.last_due_ns && !self.queue.is_empty() {
            due = self.last_due_ns;
            self.stats.held_for_order = self.stats.held_for_order.wrapping_add(1);
        }
        self.last_due_ns = due;
        // Below the capacity reserved in `new`: no allocation.
        self.queue.push_back((due, item));
        Admit::Held { due_ns: due }
    }

    /// The oldest item whose due time has come (`due_ns <= now_ns`), if any.
    #[inline]
    pub fn pop_due(&mut self, now_ns: u64) -> Option<T> {
        match self.queue.front() {
            Some(&(due, item)) if due <= now_ns => {
                self.queue.pop_front();
                self.stats.released = self.stats.released.wrapping_add(1);
                Some(item)
            }
            _ => None,
        }
    }

    /// The due time of the oldest item held, ns.
    pub fn next_due_ns(&self) -> Option<u64> {
        self.queue.front().map(|&(d, _)| d)
    }

    /// How many items are held.
    pub fn len(&self) -> usize {
        self.queue.len()
    }

    /// Whether no item is held.
    pub fn is_empty(&self) -> bool {
        self.queue.is_empty()
    }

    /// Takes every held item out, due or not (after the run: the items in flight), and returns how
    /// many there were.
    pub fn drain(&mut self) -> usize {
        let n = self.queue.len();
        self.queue.clear();
        n
    }

    /// The counters.
    pub fn stats(&self) -> DelayStats {
        self.stats
    }

    /// One delay draw, ns: `delay_ns + U{-jitter_ns..=jitter_ns}`.
    #[inline]
    fn draw_delay_ns(&mut self) -> u64 {
        let x = self.rng.next_u64();
        let j = self.cfg.jitter_ns;
        if j == 0 {
            return self.cfg.delay_ns;
        }
        // Lemire's multiply-shift: an integer in 0..=2j, each with probability within (2j + 1) / 2^64
        // of 1 / (2j + 1) (under 2^-29 for the largest jitter, 10 s).
        let span = 2 * u128::from(j) + 1;
        let k = ((u128::from(x) * span) >> 64) as u64;
        // delay - j + k, with j <= delay (checked): never below 0.
        self.cfg.delay_ns - j + k
    }
}

/// SplitMix64 (Steele, Lea and Flood 2014): a 64-bit generator, seeded by any `u64`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SplitMix64(pub(crate) u64);

impl SplitMix64 {
    #[inline]
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A uniform draw in `[0, 1)` (53 bits).
    #[inline]
    pub(crate) fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(delay_ns: u64, jitter_ns: u64, loss: f64, seed: u64) -> NetDelay {
        NetDelay {
            delay_ns,
            jitter_ns,
            loss,
            seed,
            capacity: 1024,
        }
    }

    #[test]
    fn zero_delay_passes_through_at_once() {
        let mut s = DelayStage::new(NetDelay::none(4)).unwrap();
        for t in [0u64, 5, 5, 1_000] {
            assert_eq!(s.push(t, t), Admit::Held { due_ns: t });
            assert_eq!(s.pop_due(t), Some(t));
            assert_eq!(s.pop_due(t), None);
        }
        assert_eq!(s.stats().released, 4);
    }

    #[test]
    fn a_fixed_delay_releases_each_item_exactly_at_arrival_plus_delay() {
        let d = 200_000;
        let mut s = DelayStage::new(cfg(d, 0, 0.0, 1)).unwrap();
        let arrivals = [0u64, 10, 10, 150_000, 1_000_000];
        for (i, &t) in arrivals.iter().enumerate() {
            assert_eq!(s.push(i, t), Admit::Held { due_ns: t + d });
        }
        for (i, &t) in arrivals.iter().enumerate() {
            assert_eq!(s.pop_due(t + d - 1), None, "item {i} one ns early");
            assert_eq!(s.pop_due(t + d), Some(i));
        }
        assert!(s.is_empty());
    }

    #[test]
    fn jitter_stays_in_its_bounds_with_the_closed_form_mean() {
        let (d, j, n) = (50_000u64, 20_000u64, 20_000usize);
        let mut s = DelayStage::new(NetDelay {
            capacity: n,
            ..cfg(d, j, 0.0, 7)
        })
        .unwrap();
        // Arrivals 10j apart: the queue's order never raises a due time, so each is the draw.
        let mut sum = 0f64;
        let (mut lo, mut hi) = (u64::MAX, 0);
        for i in 0..n as u64 {
            let t = i * 10 * j;
            let Admit::Held { due_ns } = s.push(i, t) else {
                panic!()
            };
            let delay = due_ns - t;
            lo = lo.min(delay);
            hi = hi.max(delay);
            sum += delay as f64;
        }
        assert_eq!(s.stats().held_for_order, 0);
        assert!(lo >= d - j && hi <= d + j, "draws in [{lo}, {hi}]");
        // Spread over most of the range (the chance of missing 1 % at either end is about e^-200).
        assert!(lo < d - j + j / 50 && hi > d + j - j / 50);
        // U{-j..=j} has mean 0 and variance j (j + 1) / 3: the mean of n draws is within 5 sigma.
        let sigma = ((j * (j + 1)) as f64 / 3.0 / n as f64).sqrt();
        let mean = sum / n as f64;
        assert!(
            (mean - d as f64).abs() < 5.0 * sigma,
            "mean {mean}, 5 sigma {}",
            5.0 * sigma
        );
    }

    #[test]
    fn the_loss_fraction_is_within_the_binomial_five_sigma_interval() {
        for (p, seed) in [(0.01, 3u64), (0.2, 4), (0.5, 5)] {
            let n = 100_000u64;
            let mut s = DelayStage::new(cfg(0, 0, p, seed)).unwrap();
            for i in 0..n {
                let _ = s.push(i, i);
                let _ = s.pop_due(i);
            }
            let lost = s.stats().lost as f64;
            let (mu, sd) = (n as f64 * p, (n as f64 * p * (1.0 - p)).sqrt());
            assert!(
                (lost - mu).abs() < 5.0 * sd,
                "p {p}: {lost} lost, expected {mu} +- {}",
                5.0 * sd
            );
            assert_eq!(s.stats().lost + s.stats().released, n);
        }
        // The ends: nothing lost, everything lost.
        let mut s = DelayStage::new(cfg(0, 0, 1.0, 9)).unwrap();
        assert!((0..100).all(|i| s.push(i, 0) == Admit::Lost));
        let mut s = DelayStage::new(cfg(0, 0, 0.0, 9)).unwrap();
        assert!((0..100).all(|i| s.push(i, 0) != Admit::Lost));
    }

    #[test]
    fn the_same_seed_gives_the_same_sequence() {
        let run = |seed| {
            let mut s = DelayStage::new(cfg(1_000, 900, 0.3, seed)).unwrap();
            (0..1_000u64)
                .map(|i| s.push(i, i * 5_000))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }

    #[test]
    fn the_queue_is_bounded_and_first_in_first_out() {
        let mut s = DelayStage::new(NetDelay {
            capacity: 2,
            ..cfg(100, 100, 0.0, 1)
        })
        .unwrap();
        let a = s.push(0u8, 0);
        let b = s.push(1u8, 0);
        assert!(matches!(a, Admit::Held { .. }) && matches!(b, Admit::Held { .. }));
        assert_eq!(s.push(2u8, 0), Admit::Full);
        assert_eq!(s.stats().full_drops, 1);
        // Released in order whatever the draws.
        assert_eq!(s.pop_due(u64::MAX), Some(0));
        assert_eq!(s.pop_due(u64::MAX), Some(1));
        assert_eq!(s.drain(), 0);
    }

    #[test]
    fn bounds_are_errors_naming_the_value() {
        let e = DelayStage::<u8>::new(cfg(10, 11, 0.0, 0)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "jitter 11 ns is above the delay 10 ns (the jitter may be at most the delay)"
        );
        let e = DelayStage::<u8>::new(cfg(0, 0, 1.5, 0)).unwrap_err();
        assert!(e.to_string().contains("loss 1.5"));
        assert!(DelayStage::<u8>::new(cfg(0, 0, f64::NAN, 0)).is_err());
        let e = DelayStage::<u8>::new(cfg(MAX_DELAY_NS + 1, 0, 0.0, 0)).unwrap_err();
        assert!(e.to_string().contains("10000000001 ns"));
        let e = DelayStage::<u8>::new(NetDelay::none(0)).unwrap_err();
        assert!(e.to_string().contains("capacity 0"));
    }
}
