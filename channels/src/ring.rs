//! The single-producer single-consumer ring protocol of the memfd link: rtrb's, over memory the ring
//! does not own.
//!
//! The protocol is rtrb 0.4's: a head index (written by the consumer only) and a tail index (written
//! by the producer only), each on its own cache line, both in `0..2 * capacity` so that a full ring
//! (`tail - head == capacity`) is told from an empty one (`tail == head`) without a spare slot. The
//! producer writes the frame into slot `tail mod capacity` in place, then publishes it with a Release
//! store of the tail; the consumer sees it with an Acquire load of the tail, copies it out, and frees the
//! slot with a Release store of the head, which the producer reads with Acquire before reusing the slot.
//! Each side keeps its own index and a cached copy of the other's, refreshed only when the cached copy
//! says full (producer) or empty (consumer), so an uncontended push or pop touches the other side's line
//! only then.
//!
//! What is new against rtrb: the memory is another process's too, so an index read from the other side
//! is never trusted to address a slot. Every slot index comes from the side's own index (always in
//! range), and a foreign index outside `0..2 * capacity`, or one that would make the ring hold more
//! than `capacity` frames, reads as "full" to the producer and "empty" to the consumer: a corrupted peer
//! can stall the link, never make this side touch memory outside its slots.
//!
//! The protocol is written once over [`Shared`], which the mapping implements with std atomics and the
//! loom model (`RUSTFLAGS='--cfg loom'`, see `docs/links.md`) with loom's.

use std::sync::atomic::Ordering;

/// The index cells the protocol needs: an atomic `u64` with load and store.
pub(crate) trait Index {
    /// Loads the index.
    fn load(&self, order: Ordering) -> u64;
    /// Stores the index.
    fn store(&self, value: u64, order: Ordering);
}

impl Index for std::sync::atomic::AtomicU64 {
    #[inline]
    fn load(&self, order: Ordering) -> u64 {
        std::sync::atomic::AtomicU64::load(self, order)
    }
    #[inline]
    fn store(&self, value: u64, order: Ordering) {
        std::sync::atomic::AtomicU64::store(self, value, order)
    }
}

/// The memory a ring lives in: two index cells shared with the other half, and `capacity` slots.
///
/// # Safety
/// An implementor guarantees, for as long as the value lives: `head` and `tail` always return the same
/// two cells, which the other half's value returns too; `capacity` is constant and at least 1; and
/// `write` and `read` access slot `i` of `capacity` slots shared with the other half, valid and aligned
/// for `Item` for every `i < capacity`.
pub(crate) unsafe trait Shared {
    /// What a slot holds.
    type Item: Copy;
    /// The index cells.
    type Idx: Index;
    /// The consumer's index.
    fn head(&self) -> &Self::Idx;
    /// The producer's index.
    fn tail(&self) -> &Self::Idx;
    /// Writes `value` into slot `slot`.
    ///
    /// # Safety
    /// `slot < capacity`, and no other access to that slot happens until the tail that publishes it is
    /// stored (the protocol's guarantee to the producer).
    unsafe fn write(&self, slot: u64, value: Self::Item);
    /// Reads slot `slot`.
    ///
    /// # Safety
    /// `slot < capacity`, it was published by a tail loaded with Acquire, and nobody writes it until the
    /// head that frees it is stored (the protocol's guarantee to the consumer).
    unsafe fn read(&self, slot: u64) -> Self::Item;
}

/// `b - a` in the ring's index space `0..2 * capacity` (the number of frames between head `a` and tail
/// `b`), assuming both are in range.
#[inline]
fn distance(a: u64, b: u64, capacity: u64) -> u64 {
    if a <= b {
        b - a
    } else {
        2 * capacity - a + b
    }
}

/// The next index after `i` in `0..2 * capacity`.
#[inline]
fn next(i: u64, capacity: u64) -> u64 {
    if i + 1 < 2 * capacity {
        i + 1
    } else {
        0
    }
}

/// The slot of index `i` in `0..2 * capacity`.
#[inline]
fn slot(i: u64, capacity: u64) -> u64 {
    if i < capacity {
        i
    } else {
        i - capacity
    }
}

/// The producing half: pushes frames.
pub(crate) struct Producer<S> {
    shared: S,
    capacity: u64,
    /// This side's index (the shared tail holds the same value once published).
    tail: u64,
    /// The consumer's head as last read.
    cached_head: u64,
}

/// The consuming half: pops frames.
pub(crate) struct Consumer<S> {
    shared: S,
    capacity: u64,
    /// This side's index (the shared head holds the same value once published).
    head: u64,
    /// The producer's tail as last read.
    cached_tail: u64,
}

impl<S> Producer<S> {
    /// The memory the ring lives in.
    pub(crate) fn shared(&self) -> &S {
        &self.shared
    }
}

impl<S> Consumer<S> {
    /// The memory the ring lives in.
    pub(crate) fn shared(&self) -> &S {
        &self.shared
    }
}

impl<S: Shared> Producer<S> {
    /// The producer of `shared`, which holds `capacity` slots, continuing from the indices it holds (0
    /// and 0 for a new ring). `None` when `capacity` is 0 or the stored indices are out of range.
    pub(crate) fn new(shared: S, capacity: u64) -> Option<Self> {
        let tail = shared.tail().load(Ordering::Acquire);
        let head = shared.head().load(Ordering::Acquire);
        let limit = capacity.checked_mul(2)?;
        if capacity == 0 || tail >= limit || head >= limit {
            return None;
        }
        Some(Producer {
            shared,
            capacity,
            tail,
            cached_head: head,
        })
    }

    /// Writes `value` into the next slot and publishes it, or hands it back when the ring is full (or
    /// the consumer's index is out of range). No allocation, no lock, no system call.
    #[inline]
    pub(crate) fn push(&mut self, value: S::Item) -> Result<(), S::Item> {
        let cap = self.capacity;
        if distance(self.cached_head, self.tail, cap) >= cap {
            let head = self.shared.head().load(Ordering::Acquire);
            if head >= 2 * cap {
                return Err(value);
            }
            self.cached_head = head;
            if distance(head, self.tail, cap) >= cap {
                return Err(value);
            }
        }
        // SAFETY: `slot` is below `cap` (from this side's own index, kept in range by `next`); the
        // slot is free: the Acquire load of the head above (now or at an earlier push) saw the consumer
        // release it, and the consumer will not read it before the Release store of the tail below.
        unsafe { self.shared.write(slot(self.tail, cap), value) };
        self.tail = next(self.tail, cap);
        self.shared.tail().store(self.tail, Ordering::Release);
        Ok(())
    }
}

impl<S: Shared> Consumer<S> {
    /// The consumer of `shared`, which holds `capacity` slots, continuing from the indices it holds.
    /// `None` when `capacity` is 0 or the stored indices are out of range.
    pub(crate) fn new(shared: S, capacity: u64) -> Option<Self> {
        let head = shared.head().load(Ordering::Acquire);
        let tail = shared.tail().load(Ordering::Acquire);
        let limit = capacity.checked_mul(2)?;
        if capacity == 0 || tail >= limit || head >= limit {
            return None;
        }
        Some(Consumer {
            shared,
            capacity,
            head,
            cached_tail: tail,
        })
    }

    /// Copies out the oldest published frame and frees its slot, or `None` when the ring is empty (or
    /// the producer's index is out of range). No allocation, no lock, no system call.
    #[inline]
    pub(crate) fn pop(&mut self) -> Option<S::Item> {
        let cap = self.capacity;
        let held = distance(self.head, self.cached_tail, cap);
        if held == 0 || held > cap {
            let tail = self.shared.tail().load(Ordering::Acquire);
            if tail >= 2 * cap {
                return None;
            }
            self.cached_tail = tail;
            let held = distance(self.head, tail, cap);
            if held == 0 || held > cap {
                return None;
            }
        }
        // SAFETY: `slot` is below `cap` (from this side's own index); the slot was published: the
        // Acquire load of the tail (now or at an earlier pop) saw the producer's Release store after
        // its write, and the producer will not write it again before the Release store of the head below.
        let value = unsafe { self.shared.read(slot(self.head, cap)) };
        self.head = next(self.head, cap);
        self.shared.head().store(self.head, Ordering::Release);
        Some(value)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::UnsafeCell;
    use std::sync::atomic::AtomicU64;

    /// A ring in plain process memory, for single-thread checks of the index arithmetic.
    struct Local {
        head: AtomicU64,
        tail: AtomicU64,
        slots: Vec<UnsafeCell<u64>>,
    }

    // SAFETY: the cells are the struct's own, constant; `slots.len()` is the capacity the tests pass.
    unsafe impl Shared for &Local {
        type Item = u64;
        type Idx = AtomicU64;
        fn head(&self) -> &AtomicU64 {
            &self.head
        }
        fn tail(&self) -> &AtomicU64 {
            &self.tail
        }
        unsafe fn write(&self, slot: u64, value: u64) {
            // SAFETY: the caller's contract (in range, exclusive).
            unsafe { *self.slots[slot as usize].get() = value }
        }
        unsafe fn read(&self, slot: u64) -> u64 {
            // SAFETY: the caller's contract (in range, published).
            unsafe { *self.slots[slot as usize].get() }
        }
    }

    fn local(capacity: usize) -> Local {
        Local {
            head: AtomicU64::new(0),
            tail: AtomicU64::new(0),
            slots: (0..capacity).map(|_| UnsafeCell::new(0)).collect(),
        }
    }

    #[test]
    fn push_pop_full_empty_and_wrap_around() {
        for cap in [1u64, 2, 3, 7] {
            let mem = local(cap as usize);
            let mut p = Producer::new(&mem, cap).unwrap();
            let mut c = Consumer::new(&mem, cap).unwrap();
            let mut next_in = 0u64;
            let mut next_out = 0u64;
            // Many times round the index space 0..2cap, at every fill level.
            for round in 0..(10 * cap) {
                assert_eq!(c.pop(), None, "empty at round {round}");
                let fill = 1 + round % cap;
                for _ in 0..fill {
                    p.push(next_in).unwrap();
                    next_in += 1;
                }
                if fill == cap {
                    assert_eq!(p.push(999), Err(999), "full at cap {cap}");
                }
                for _ in 0..fill {
                    assert_eq!(c.pop(), Some(next_out));
                    next_out += 1;
                }
            }
            assert!(mem.tail.load(Ordering::Relaxed) < 2 * cap);
        }
    }

    #[test]
    fn corrupt_foreign_indices_stall_never_address() {
        let mem = local(4);
        let mut p = Producer::new(&mem, 4).unwrap();
        let mut c = Consumer::new(&mem, 4).unwrap();
        p.push(1).unwrap();
        // The "consumer" writes garbage into the head: the producer refuses once its cache runs out.
        mem.head.store(u64::MAX, Ordering::Relaxed);
        for v in 2..5 {
            p.push(v).unwrap();
        }
        assert_eq!(p.push(5), Err(5));
        mem.head.store(0, Ordering::Relaxed);
        // The "producer" writes garbage into the tail: the consumer reads its cached frames, then none.
        assert_eq!(c.pop(), Some(1));
        mem.tail.store(9, Ordering::Relaxed); // 9 >= 2 * 4
        for v in 2..5 {
            assert_eq!(c.pop(), Some(v), "cached tail still good");
        }
        assert_eq!(c.pop(), None);
        // Head 0, tail 7: both in range, but "7 frames" in a ring of 4: empty, not a read.
        mem.head.store(0, Ordering::Relaxed);
        mem.tail.store(7, Ordering::Relaxed);
        let mut c2 = Consumer::new(&mem, 4).unwrap();
        assert_eq!(c2.pop(), None);
        assert!(Producer::new(&mem, 0).is_none());
        mem.tail.store(8, Ordering::Relaxed);
        assert!(Consumer::new(&mem, 4).is_none(), "index 8 is out of 0..8");
    }
}

/// The protocol under loom's model checker: every interleaving (up to a preemption bound) of one
/// producer and one consumer thread, with loom's `UnsafeCell` for the slots so that a slot read before
/// its write is published, or written before its read is released, fails the model.
///
/// Run: `RUSTFLAGS='--cfg loom' cargo test -p deltaloop-channels --lib --release loom` (see
/// `docs/links.md`, "Between processes").
#[cfg(all(test, loom))]
mod loom_model {
    use super::*;
    use loom::cell::UnsafeCell;
    use loom::sync::atomic::AtomicU64;
    use loom::sync::Arc;

    impl Index for AtomicU64 {
        fn load(&self, order: Ordering) -> u64 {
            AtomicU64::load(self, order)
        }
        fn store(&self, value: u64, order: Ordering) {
            AtomicU64::store(self, value, order)
        }
    }

    struct Model {
        head: AtomicU64,
        tail: AtomicU64,
        slots: Vec<UnsafeCell<u64>>,
    }

    // SAFETY: the slots are shared by the two halves under the ring protocol, which is what the model
    // checks: loom fails it on any access to a slot that the protocol does not order.
    unsafe impl Sync for Model {}

    #[derive(Clone)]
    struct Mem(Arc<Model>);

    // SAFETY: the cells are the model's own, shared through the Arc by both halves; `slots.len()` is
    // the capacity the tests pass.
    unsafe impl Shared for Mem {
        type Item = u64;
        type Idx = AtomicU64;
        fn head(&self) -> &AtomicU64 {
            &self.0.head
        }
        fn tail(&self) -> &AtomicU64 {
            &self.0.tail
        }
        unsafe fn write(&self, slot: u64, value: u64) {
            // SAFETY: the caller's contract; loom checks it (a racing access fails the model).
            self.0.slots[slot as usize].with_mut(|p| unsafe { *p = value })
        }
        unsafe fn read(&self, slot: u64) -> u64 {
            // SAFETY: the caller's contract; loom checks it.
            self.0.slots[slot as usize].with(|p| unsafe { *p })
        }
    }

    fn mem(capacity: usize) -> Mem {
        Mem(Arc::new(Model {
            head: AtomicU64::new(0),
            tail: AtomicU64::new(0),
            slots: (0..capacity).map(|_| UnsafeCell::new(0)).collect(),
        }))
    }

    /// `n` values through a ring of `capacity` slots between two threads: they all arrive, in order,
    /// intact; a refused push hands its value back; the consumer sees "empty" and the producer "full".
    fn run(capacity: u64, n: u64) {
        let m = mem(capacity as usize);
        let mut p = Producer::new(m.clone(), capacity).unwrap();
        let mut c = Consumer::new(m, capacity).unwrap();
        let producer = loom::thread::spawn(move || {
            let mut fulls = 0u64;
            for v in 0..n {
                let mut value = 100 + v;
                loop {
                    match p.push(value) {
                        Ok(()) => break,
                        Err(back) => {
                            assert_eq!(back, 100 + v, "a refused push hands its value back");
                            value = back;
                            fulls += 1;
                            loom::thread::yield_now();
                        }
                    }
                }
            }
            fulls
        });
        let mut expected = 0;
        while expected < n {
            match c.pop() {
                Some(v) => {
                    assert_eq!(v, 100 + expected, "lost, duplicated or torn");
                    expected += 1;
                }
                None => loom::thread::yield_now(),
            }
        }
        let _fulls = producer.join().unwrap();
        assert_eq!(c.pop(), None, "nothing beyond the last value");
    }

    /// Capacity 1, three values: every push after the first can meet a full ring; the indices wrap
    /// (0, 1, 0 in `0..2`).
    #[test]
    fn loom_capacity_one_wraps() {
        loom::model(|| run(1, 3));
    }

    /// Capacity 2, five values: the indices go once round `0..4` and on, through full and empty.
    #[test]
    fn loom_capacity_two_wraps() {
        let mut b = loom::model::Builder::new();
        b.preemption_bound = Some(3);
        b.check(|| run(2, 5));
    }
}
