//! Plain data: the payloads that may cross a process boundary.

/// A payload that may be written by one process and read by another: plain bytes, nothing more.
///
/// A memfd link between processes ([`crate::MemfdLink`], [`crate::memfd_rx`]) copies frames through
/// shared memory that another process writes, so the payload type must not care which process made its
/// bytes. Between threads of one process every link kind takes any `Copy` type; only the process
/// constructors ask for `Plain`.
///
/// Implemented for the integer and floating-point types, `()`, and arrays of `Plain` types. A payload
/// struct of the caller's (e.g. `#[derive(Clone, Copy)] #[repr(C)] struct Counts([i64; 3])`) may
/// implement it with `unsafe impl`.
///
/// # Safety
/// An implementor guarantees that:
/// * every bit pattern of `size_of::<Self>()` bytes is a valid `Self` (so no `bool`, `char`, enum, or
///   `NonZero*`), padding aside;
/// * `Self` holds no pointer, reference, `Box`, fd or any other value whose meaning depends on the
///   address space or the process (a `&'static str` of one process is garbage in another);
/// * its layout is the same in the two processes (they run the same binary, which the link's header
///   checks by size, alignment and type name, not by meaning).
pub unsafe trait Plain: Copy + Send + 'static {}

macro_rules! plain {
    ($($t:ty),*) => {
        $(
            // SAFETY: a primitive number: every bit pattern is a value, and it holds no pointer.
            unsafe impl Plain for $t {}
        )*
    };
}

plain!(
    u8,
    u16,
    u32,
    u64,
    u128,
    usize,
    i8,
    i16,
    i32,
    i64,
    i128,
    isize,
    f32,
    f64,
    ()
);

// SAFETY: an array of plain values has no bytes but theirs (no padding between elements) and no pointer.
unsafe impl<T: Plain, const N: usize> Plain for [T; N] {}
