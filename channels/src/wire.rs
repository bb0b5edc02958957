//! The wire form of a payload: what a UDP link ([`crate::udp_tx`], [`crate::udp_rx`]) puts in a
//! datagram, little-endian, field by field.

/// A payload with a fixed little-endian wire form, for links that leave the machine's memory (the UDP
/// link between hosts).
///
/// Not [`crate::Plain`]'s bytes: a `Plain` type may have padding (its bytes there are uninitialised,
/// so they cannot be sent), and may hold a `bool` whose only valid bytes are 0 and 1, which `Plain`'s
/// contract can promise for a memfd ring written by the same executable but not for a datagram that
/// any host can send. A `Wire` type writes its fields one by one and checks them on the way in:
/// [`Wire::from_wire`] returns `None` for bytes that are no value (a `bool` byte of 2), and the
/// receiver counts the datagram as malformed. A safe trait: a wrong implementation gives wrong values,
/// never undefined behaviour.
///
/// Implemented for the integer and floating-point types, `bool`, `()` and arrays of `Wire` types.
pub trait Wire: Copy + Send + 'static {
    /// The length of the wire form, bytes (fixed).
    const WIRE_BYTES: usize;

    /// Writes the wire form into `out`, which is exactly [`Wire::WIRE_BYTES`] long.
    fn to_wire(&self, out: &mut [u8]);

    /// Reads a value from `bytes`, exactly [`Wire::WIRE_BYTES`] long; `None` when they are no value.
    fn from_wire(bytes: &[u8]) -> Option<Self>;
}

macro_rules! wire_number {
    ($($t:ty),*) => {
        $(
            impl Wire for $t {
                const WIRE_BYTES: usize = std::mem::size_of::<$t>();

                #[inline]
                fn to_wire(&self, out: &mut [u8]) {
                    out.copy_from_slice(&self.to_le_bytes());
                }

                #[inline]
                fn from_wire(bytes: &[u8]) -> Option<Self> {
                    Some(<$t>::from_le_bytes(bytes.try_into().ok()?))
                }
            }
        )*
    };
}

wire_number!(u8, u16, u32, u64, u128, i8, i16, i32, i64, i128, f32, f64);

impl Wire for bool {
    const WIRE_BYTES: usize = 1;

    #[inline]
    fn to_wire(&self, out: &mut [u8]) {
        out[0] = u8::from(*self);
    }

    #[inline]
    fn from_wire(bytes: &[u8]) -> Option<Self> {
        match bytes {
            [0] => Some(false),
            [1] => Some(true),
            _ => None,
        }
    }
}

impl Wire for () {
    const WIRE_BYTES: usize = 0;

    #[inline]
    fn to_wire(&self, _out: &mut [u8]) {}

    #[inline]
    fn from_wire(bytes: &[u8]) -> Option<Self> {
        bytes.is_empty().then_some(())
    }
}

impl<T: Wire, const N: usize> Wire for [T; N] {
    const WIRE_BYTES: usize = N * T::WIRE_BYTES;

    #[inline]
    fn to_wire(&self, out: &mut [u8]) {
        if T::WIRE_BYTES == 0 {
            return;
        }
        for (v, chunk) in self.iter().zip(out.chunks_exact_mut(T::WIRE_BYTES)) {
            v.to_wire(chunk);
        }
    }

    #[inline]
    fn from_wire(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != Self::WIRE_BYTES {
            return None;
        }
        let w = T::WIRE_BYTES;
        // Element 0 first: the fill value for the elements after a failure (never returned).
        let first = match N {
            0 => return Some(std::array::from_fn(|_| unreachable_fill())),
            _ => T::from_wire(&bytes[..w])?,
        };
        let mut ok = true;
        let out = std::array::from_fn(|i| match T::from_wire(&bytes[i * w..(i + 1) * w]) {
            Some(v) => v,
            None => {
                ok = false;
                first
            }
        });
        ok.then_some(out)
    }
}

/// The closure `from_fn` is given for a zero-length array: never called.
#[inline]
fn unreachable_fill<T>() -> T {
    unreachable!("a zero-length array has no element to make")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round<T: Wire + PartialEq + std::fmt::Debug>(v: T) {
        let mut buf = vec![0u8; T::WIRE_BYTES];
        v.to_wire(&mut buf);
        assert_eq!(T::from_wire(&buf), Some(v));
    }

    #[test]
    fn numbers_arrays_and_bools_round_trip_little_endian() {
        round(0x0102_0304_0506_0708u64);
        round(-5i32);
        round(1.5f64);
        round([1.0f64, -2.0, 3.5]);
        round([[1u32, 2], [3, 4]]);
        round(true);
        round(());
        round([0u8; 0]);
        let mut b = [0u8; 4];
        0x0102_0304u32.to_wire(&mut b);
        assert_eq!(b, [4, 3, 2, 1]);
    }

    #[test]
    fn bytes_that_are_no_value_are_refused() {
        assert_eq!(bool::from_wire(&[2]), None);
        assert_eq!(<[bool; 3]>::from_wire(&[1, 0, 7]), None);
        assert_eq!(
            <[bool; 3]>::from_wire(&[1, 0, 1]),
            Some([true, false, true])
        );
        assert_eq!(u32::from_wire(&[1, 2, 3]), None);
        assert_eq!(<[u16; 2]>::from_wire(&[1, 2, 3]), None);
    }
}
