//! The messages that travel around the ring of boards, one per period per link (`docs/design.md`):
//!
//! ```text
//! plant --CountsSample--> encoder board --JointStates--> control board --Commands--> dac board --DacCodes--> plant
//! ```
//!
//! All are small `Copy` values so that a link moves them without allocation. The frame around them (sequence
//! number, sample instant, send instant) belongs to the links (`deltaloop-channels`).
//!
//! A message carries what its receiver uses, nothing more (issue 9): what only traces and tests read (the
//! reference and the measured angle a command was computed from) stays on the board that produced it
//! ([`crate::boards::ControlBoard::last_angles`]) and the runtime records it there, out of band. The
//! unwrapped total counts stay on the encoder board ([`crate::boards::EncoderBoard::total_counts`]): the
//! control board's counter-jump and stuck-counter trips round them back from the angles, which the encoder
//! board computes as count times the angle of one count. The states
//! stay `f64`: `f32` states moved the main job's tracking error by 1e-4 counts, but the frame size hardly
//! moves the hop (`docs/benchmarks.md`), and `f64` keeps every golden trace as it was.
//!
//! Each is `#[repr(C)]` and [`Plain`](deltaloop_channels::Plain): a memfd link between two processes of
//! the same executable (`--isolation process`) carries it as bytes. The three of numbers alone are plain
//! by construction; [`DacCodes`] holds a `bool`, and why no other byte can be read there is written at
//! its `unsafe impl`.

/// The number of joints of the DELTA robot.
pub const JOINTS: usize = 3;

/// What the plant's encoder interface gives at a sampling instant: the raw hardware counter of each joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(C)]
pub struct CountsSample {
    /// Raw counter value of each joint's motor encoder, wrapped at the counter width (counts).
    pub counts: [u32; JOINTS],
}

/// What the encoder board gives the control board: per joint, the motor angle and the state-variable
/// filter's velocity and acceleration (motor side, rad, rad/s, rad/s^2).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct JointStates {
    /// Unwrapped motor angle from the encoder, rad (motor side).
    pub q: [f64; JOINTS],
    /// Filtered velocity `q'f`, rad/s.
    pub dq: [f64; JOINTS],
    /// Filtered acceleration `q''f`, rad/s^2.
    pub ddq: [f64; JOINTS],
}

/// What the control board gives the D/A board: the amplifier command of each joint (the reference and the
/// measured angle it was computed from stay on the board: [`crate::boards::ControlBoard::last_angles`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct Commands {
    /// Command of each joint's amplifier, V (what the D/A must output).
    pub u_v: [f64; JOINTS],
}

/// What the D/A board writes to the hardware: one converter code per joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[repr(C)]
pub struct DacCodes {
    /// Bipolar two's-complement D/A code of each joint (see `deltaloop_sim::dac`).
    pub codes: [i32; JOINTS],
    /// These are the watchdog's zero volts, written because no command came: they carry no sample's value
    /// (the plant counts no deadline met and no end-to-end latency for them).
    pub watchdog_zero: bool,
}

// SAFETY: three `u32`s, `repr(C)`: no padding, every bit pattern a value, no pointer.
unsafe impl deltaloop_channels::Plain for CountsSample {}
// SAFETY: nine `f64`s, `repr(C)`: no padding, every bit pattern a value (NaNs included), no pointer.
unsafe impl deltaloop_channels::Plain for JointStates {}
// SAFETY: three `f64`s, `repr(C)`: as above.
unsafe impl deltaloop_channels::Plain for Commands {}
// SAFETY: `DacCodes` is three `i32`s and a `bool` (`repr(C)`: 12 bytes, the `bool` at offset 12, 3
// bytes of padding); the `i32`s take every bit pattern, the `bool` only 0 and 1, so the trait's first
// condition holds for the bytes that can be *read*, which is what it protects: the only writer of a
// memfd link's slots is the sending half (`Tx<DacCodes>`) in a process of this same executable (the
// link's header checks the size, alignment and name of `Frame<DacCodes>` before either half opens it;
// the memfd is created by the parent and inherited only by the two worker processes the link joins,
// named nowhere in the filesystem), and it writes each frame whole, from a valid `DacCodes` made by safe
// code (so 0 or 1 at offset 12), before publishing it with a Release store; the receiver reads a slot
// only after the matching Acquire load, and never a slot that was not published. No process outside
// the run can map the memory, so no other byte can be there when it is read. (A wire form with a
// `u8` flag would hold the same two values; the `bool` keeps the 35 uses of the field as they are.)
unsafe impl deltaloop_channels::Plain for DacCodes {}

/// The wire forms (`deltaloop_channels::Wire`) of the four messages, for the UDP link between hosts:
/// each field in declaration order, little-endian (`docs/links.md`, "Between hosts"). A `DacCodes`
/// flag byte other than 0 or 1 is no value: the receiver counts that datagram as malformed.
mod wire {
    use deltaloop_channels::Wire;

    use super::{Commands, CountsSample, DacCodes, JointStates, JOINTS};

    impl Wire for CountsSample {
        const WIRE_BYTES: usize = <[u32; JOINTS]>::WIRE_BYTES;

        fn to_wire(&self, out: &mut [u8]) {
            self.counts.to_wire(out);
        }

        fn from_wire(bytes: &[u8]) -> Option<Self> {
            Some(CountsSample {
                counts: Wire::from_wire(bytes)?,
            })
        }
    }

    impl Wire for JointStates {
        const WIRE_BYTES: usize = 3 * <[f64; JOINTS]>::WIRE_BYTES;

        fn to_wire(&self, out: &mut [u8]) {
            let n = <[f64; JOINTS]>::WIRE_BYTES;
            self.q.to_wire(&mut out[..n]);
            self.dq.to_wire(&mut out[n..2 * n]);
            self.ddq.to_wire(&mut out[2 * n..]);
        }

        fn from_wire(bytes: &[u8]) -> Option<Self> {
            let n = <[f64; JOINTS]>::WIRE_BYTES;
            if bytes.len() != Self::WIRE_BYTES {
                return None;
            }
            Some(JointStates {
                q: Wire::from_wire(&bytes[..n])?,
                dq: Wire::from_wire(&bytes[n..2 * n])?,
                ddq: Wire::from_wire(&bytes[2 * n..])?,
            })
        }
    }

    impl Wire for Commands {
        const WIRE_BYTES: usize = <[f64; JOINTS]>::WIRE_BYTES;

        fn to_wire(&self, out: &mut [u8]) {
            self.u_v.to_wire(out);
        }

        fn from_wire(bytes: &[u8]) -> Option<Self> {
            Some(Commands {
                u_v: Wire::from_wire(bytes)?,
            })
        }
    }

    impl Wire for DacCodes {
        const WIRE_BYTES: usize = <[i32; JOINTS]>::WIRE_BYTES + 1;

        fn to_wire(&self, out: &mut [u8]) {
            let n = <[i32; JOINTS]>::WIRE_BYTES;
            self.codes.to_wire(&mut out[..n]);
            self.watchdog_zero.to_wire(&mut out[n..]);
        }

        fn from_wire(bytes: &[u8]) -> Option<Self> {
            let n = <[i32; JOINTS]>::WIRE_BYTES;
            if bytes.len() != Self::WIRE_BYTES {
                return None;
            }
            Some(DacCodes {
                codes: Wire::from_wire(&bytes[..n])?,
                watchdog_zero: Wire::from_wire(&bytes[n..])?,
            })
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        fn round_trip<T: Wire + PartialEq + std::fmt::Debug>(v: T) -> Vec<u8> {
            let mut buf = vec![0u8; T::WIRE_BYTES];
            v.to_wire(&mut buf);
            assert_eq!(T::from_wire(&buf), Some(v));
            assert_eq!(
                T::from_wire(&buf[..buf.len() - 1]),
                None,
                "a short datagram is no value"
            );
            buf
        }

        #[test]
        fn each_message_crosses_the_wire_unchanged_field_by_field_little_endian() {
            let c = round_trip(CountsSample {
                counts: [1, 0x0102_0304, u32::MAX],
            });
            assert_eq!(c.len(), 12);
            assert_eq!(&c[4..8], &[4, 3, 2, 1], "little-endian");
            let s = round_trip(JointStates {
                q: [1.5, -2.0, f64::MIN_POSITIVE],
                dq: [0.0, -0.0, 3.25],
                ddq: [1e300, -1e-300, 7.0],
            });
            assert_eq!(s.len(), 72);
            assert_eq!(&s[..8], &1.5f64.to_le_bytes());
            assert_eq!(&s[64..], &7.0f64.to_le_bytes(), "ddq last");
            assert_eq!(
                round_trip(Commands {
                    u_v: [1.0, -10.0, 0.5]
                })
                .len(),
                24
            );
            let d = round_trip(DacCodes {
                codes: [-2048, 0, 2047],
                watchdog_zero: true,
            });
            assert_eq!((d.len(), d[12]), (13, 1));
        }

        #[test]
        fn a_dac_flag_byte_other_than_0_or_1_is_no_value() {
            let mut buf = vec![0u8; DacCodes::WIRE_BYTES];
            DacCodes::default().to_wire(&mut buf);
            buf[12] = 2;
            assert_eq!(DacCodes::from_wire(&buf), None);
        }
    }
}
